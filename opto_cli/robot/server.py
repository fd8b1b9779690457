"""Serve any `Robot` over the robot protocol (docs/robot-protocol.md): the reference server.

`opto robot serve` runs it on the simulated Sawyer; a lab's own server for its own arm speaks
the same lines (docs/robot-adapter-ros.md). One thread per connection; the robot itself runs one
handover at a time. A request the server cannot read gets an error reply and the connection
stays open: a malformed line never takes the server down.
"""

from __future__ import annotations

import contextlib
import socket
import socketserver
import threading
from collections.abc import Mapping
from typing import Any

from opto_cli.robot import Robot
from opto_cli.robot.remote import (
    CAPABILITIES,
    MAX_LINE,
    PROTOCOL_VERSION,
    ProtocolViolationError,
    decode,
    encode,
    params_from_wire,
    person_from_wire,
    result_to_wire,
)


class RobotServer(socketserver.ThreadingTCPServer):
    """A robot behind `tcp://host:port`; `port` 0 picks a free one (see `url`)."""

    allow_reuse_address = True
    daemon_threads = True

    def __init__(
        self,
        robot: Robot,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        name: str = "robot",
        capabilities: tuple[str, ...] = CAPABILITIES,
        workspace: Mapping[str, Any] | None = None,
    ) -> None:
        self.robot = robot
        self.robot_name = name
        self.capabilities = capabilities
        self.workspace_reply = dict(workspace or {"statement": "not stated"})
        self.robot_lock = threading.Lock()
        self._connections: set[socket.socket] = set()
        self._connections_lock = threading.Lock()
        super().__init__((host, port), _Handler)

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        shown = host.decode() if isinstance(host, bytes) else str(host)
        return f"tcp://[{shown}]:{port}" if ":" in shown else f"tcp://{shown}:{port}"

    def track(self, sock: socket.socket, open_: bool) -> None:
        with self._connections_lock:
            (self._connections.add if open_ else self._connections.discard)(sock)

    def drop_connections(self) -> None:
        """Close every open connection at once, as a crashed server would."""
        with self._connections_lock:
            for sock in list(self._connections):
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)
                sock.close()
            self._connections.clear()

    def reply_to(self, message: dict[str, Any]) -> dict[str, Any]:
        """The reply to one request (plain data: the handler frames it)."""
        rid = message.get("id")
        kind = message.get("type")
        try:
            if kind == "hello":
                version = message.get("protocol")
                if version != PROTOCOL_VERSION:
                    return {
                        "id": rid,
                        "type": "error",
                        "error": "unsupported_version",
                        "message": f"this server speaks robot protocol {PROTOCOL_VERSION}, "
                        f"not {version!r}",
                        "supported": [PROTOCOL_VERSION],
                    }
                return {
                    "id": rid,
                    "type": "hello",
                    "protocol": PROTOCOL_VERSION,
                    "robot": self.robot_name,
                    "capabilities": list(self.capabilities),
                }
            if kind == "workspace":
                return {"id": rid, "type": "workspace", **self.workspace_reply}
            if kind == "handover":
                params = params_from_wire(message.get("params"))
                person = person_from_wire(message.get("person"))
                seed = message.get("seed")
                if isinstance(seed, bool) or not isinstance(seed, int):
                    raise ProtocolViolationError(f"seed: expected an integer, got {seed!r}")
                with self.robot_lock:
                    try:
                        result = self.robot.handover(params, person, seed)
                    except Exception as exc:  # the robot's own trouble: reported, not fatal
                        return _error(rid, "robot_error", f"{type(exc).__name__}: {exc}")
                return {"id": rid, "type": "result", "result": result_to_wire(result)}
        except ProtocolViolationError as exc:
            return _error(rid, "bad_request", str(exc))
        return _error(rid, "unknown_type", f"unknown request type {kind!r}")


def _error(rid: Any, code: str, message: str) -> dict[str, Any]:
    return {"id": rid, "type": "error", "error": code, "message": message}


class _Handler(socketserver.StreamRequestHandler):
    server: RobotServer

    def handle(self) -> None:
        self.server.track(self.connection, True)
        try:
            while True:
                line = self.rfile.readline(MAX_LINE + 1)
                if not line:
                    return
                if not line.endswith(b"\n"):
                    self._send(_error(None, "bad_json", f"line longer than {MAX_LINE} bytes"))
                    return
                if not line.strip():
                    continue
                try:
                    message = decode(line)
                except ProtocolViolationError as exc:
                    self._send(_error(None, "bad_json", str(exc)))
                    continue
                self._send(self.server.reply_to(message))
        except OSError:
            return  # the client went away
        finally:
            self.server.track(self.connection, False)

    def _send(self, reply: dict[str, Any]) -> None:
        self.wfile.write(encode(reply))
        self.wfile.flush()


def serve_in_thread(server: RobotServer) -> threading.Thread:
    """Run `server` in a daemon thread (tests, embedding); stop it with `server.shutdown()`."""
    thread = threading.Thread(target=server.serve_forever, name="robot-server", daemon=True)
    thread.start()
    return thread


def simulated_workspace() -> dict[str, Any]:
    """What the simulated Sawyer says of its workspace."""
    from opto_cli.robot.limits import PARAMETER_LIMITS

    return {
        "ranges": {name: [low, high] for name, (low, _, high) in PARAMETER_LIMITS.items()},
        "statement": "positions inside these bounds may still be out of the arm's reach: such "
        "a handover fails no_trajectory (the target not reached within reach_tolerance)",
    }
