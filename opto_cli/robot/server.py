"""Serve any robot backend over the robot protocol (docs/robot-protocol.md): the reference server.

`opto robot serve` runs it on the simulated Sawyer; a lab's bridge to its own arm hosts its own
`Backend` in it (`opto robot ros-bridge`, docs/ros.md). One thread per connection, a bounded
number of connections, and one handover on the arm at a time. A request the server cannot read
gets an error reply and the connection stays open: a malformed line never takes the server down.

Version 2 (negotiated in `hello`) adds what a real arm needs: every handover carries the
session's key, and a key already run is answered from the record (never run twice); a handover
runs in its own thread so that `cancel` (and a dropped connection) reach the arm while it moves,
and a progress message goes out every `heartbeat` seconds while it does. Version 3 lists the
controls the backend applies in `hello` (each with its unit and range) and carries a handover's
controls by those names. Version 1 clients get version 1's behaviour, one request after another.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import socketserver
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from opto_cli.errors import OptoError
from opto_cli.limits import JOURNAL_BYTES, UnreadableError, read_input
from opto_cli.robot import (
    Backend,
    Robot,
    RobotBackend,
    cancelled_result,
    stopped_result,
    unknown_result,
)
from opto_cli.robot.control import HandoverControl, SafetyStop, SafetyStopError
from opto_cli.robot.controls import CONTROLS, PAPER
from opto_cli.robot.types import Controls, HandoverRequest, HandoverResult
from opto_cli.robot.wire import (
    CAPABILITIES,
    MAX_LINE,
    PARAMETERS,
    PROTOCOL_VERSIONS,
    ProtocolViolationError,
    controls_to_wire,
    decode,
    encode,
    handover_key,
    params_from_wire,
    params_to_wire,
    payload_from_wire,
    person_from_wire,
    person_to_wire,
    request_id,
    result_to_wire,
    within_ranges,
)

RECORD_SIZE = 4096  # handover keys remembered (about 2 KB each)
MAX_CONNECTIONS = 16  # a lab runs one session per arm; more is a mistake or an attack
BACKLOG = 128  # pending connections the kernel queues
SEND_TIMEOUT = 10.0  # s a reply may take to leave: a client that stops reading is dropped
IDLE_TIMEOUT = 900.0  # s without a request (and no handover running) before a connection closes
HEARTBEAT = 1.0  # s between progress messages while a version-2 handover runs
STOP_WAIT = 5.0  # s a stopping server waits for the handover it cancelled to end


@dataclass
class _Entry:
    """One handover key: what it asked (`fingerprint`) and, once done, its result."""

    fingerprint: str
    result: dict[str, Any] | None = None
    done: threading.Event = field(default_factory=threading.Event)
    lost: bool = False  # started before the server restarted, never finished: cannot know


class KeyRecord:
    """The keys this server has run, newest last, at most `size` of them; with a `journal`
    file, kept across restarts (a key started but never finished is then `unknown`)."""

    def __init__(self, size: int = RECORD_SIZE, journal: Path | None = None) -> None:
        self.size = size
        self._entries: OrderedDict[str, _Entry] = OrderedDict()
        self._lock = threading.Lock()
        self._journal = journal
        if journal is not None:
            try:
                if journal.exists():
                    self._load(journal)
                with journal.open("a", encoding="utf-8"):
                    pass  # writable: found out now, not at the first handover
            except (OSError, UnicodeDecodeError) as exc:
                raise OptoError(
                    f"cannot use {journal} as the handover journal ({exc})",
                    hint="Give a file this user can read and write (it is appended to).",
                ) from None

    def _load(self, journal: Path) -> None:
        try:
            text = read_input(journal, JOURNAL_BYTES).decode("utf-8")
        except UnreadableError as exc:
            raise OSError(exc.reason) from None
        for line in text.splitlines():
            try:
                item = json.loads(line)
                key, fp = str(item["key"]), str(item["fingerprint"])
            except (ValueError, KeyError, TypeError):
                continue  # a line torn by a crash
            entry = _Entry(fp)
            if item.get("result") is not None:
                entry.result = item["result"]
            else:
                entry.lost = True
            entry.done.set()
            self._remember(key, entry)

    def _remember(self, key: str, entry: _Entry) -> None:
        self._entries[key] = entry
        self._entries.move_to_end(key)
        while len(self._entries) > self.size:
            self._entries.popitem(last=False)

    def _write(self, item: dict[str, Any]) -> None:
        if self._journal is not None:
            with self._journal.open("a", encoding="utf-8") as f:
                f.write(json.dumps(item, separators=(",", ":")) + "\n")
                f.flush()

    def claim(self, key: str, fingerprint: str) -> tuple[_Entry, bool]:
        """The key's entry, and whether the caller is the one to run it."""
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None:
                return entry, False
            entry = _Entry(fingerprint)
            self._remember(key, entry)
            self._write({"key": key, "fingerprint": fingerprint})
            return entry, True

    def finish(self, key: str, entry: _Entry, result: dict[str, Any]) -> None:
        with self._lock:
            entry.result = result
            self._write({"key": key, "fingerprint": entry.fingerprint, "result": result})
        entry.done.set()

    @property
    def durable(self) -> bool:
        """Whether the record survives a restart (it is kept in a journal file)."""
        return self._journal is not None

    def __len__(self) -> int:
        return len(self._entries)


def fingerprint(
    message: dict[str, Any],
    params: Controls | None = None,
    defaults: Mapping[str, float] = MappingProxyType({}),
) -> str:
    """What a handover request asks, so that a key reused for another handover is caught: the
    paper's five and any other control off the server's default (a version-2 request and a
    version-3 one for the same handover are the same; a journal from before version 3 holds)."""
    if params is None:
        params = params_from_wire(message.get("params"))
    off = {
        name: params[name]
        for name in params
        if name not in PAPER and params[name] != defaults.get(name, CONTROLS[name].default)
    }
    asked = {
        "params": {**params_to_wire(params), **off},
        "person": person_to_wire(person_from_wire(message.get("person"))),
        "seed": message.get("seed"),
    }
    if message.get("object") is not None:
        asked["object"] = message["object"]
    return hashlib.sha256(json.dumps(asked, sort_keys=True).encode()).hexdigest()[:16]


class Connection:
    """One client's connection: its negotiated version, the handover in flight, its writes."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.version: int | None = None  # None until hello
        self.inflight: tuple[str, HandoverControl] | None = None
        self.worker: threading.Thread | None = None
        self.running = False  # a version-2 handover is under way (until its reply is sent)
        self._send_lock = threading.Lock()
        self.closed = False

    def send(self, message: dict[str, Any]) -> None:
        data = encode(message)
        with self._send_lock:
            if self.closed:
                return
            try:
                self.sock.sendall(data)
            except OSError:  # a send that times out or fails: the client is gone
                self.close()

    def close(self) -> None:
        self.closed = True
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)


class RobotServer(socketserver.ThreadingTCPServer):
    """A robot backend behind `tcp://host:port`; `port` 0 picks a free one (see `url`).

    `robot` is a `Backend`, or any `Robot` (hosted through `RobotBackend`). `versions` are the
    protocol versions it speaks (`(1,)` makes a version-1 server, as opto 0.1's was); `strict`
    refuses every request before `hello` (error `hello_first`), as a careful lab's server may.
    `controls` are those the backend applies, listed in version 3's `hello` (default: a
    `Robot`'s own `controls`, the paper's five for any other backend); `defaults` the values of
    those a request does not carry (a version-1 or -2 one carries the paper's five only):
    the controls' own defaults unless given (`opto robot serve`: the protocol's `[robot]`).
    """

    allow_reuse_address = True
    daemon_threads = True
    request_queue_size = BACKLOG

    def __init__(
        self,
        robot: Backend | Robot,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        name: str = "robot",
        capabilities: tuple[str, ...] = CAPABILITIES,
        workspace: Mapping[str, Any] | None = None,
        firmware: str = "",
        adapter: str = "",
        versions: tuple[int, ...] = PROTOCOL_VERSIONS,
        strict: bool = False,
        max_connections: int = MAX_CONNECTIONS,
        record_size: int = RECORD_SIZE,
        journal: Path | None = None,
        send_timeout: float = SEND_TIMEOUT,
        idle_timeout: float = IDLE_TIMEOUT,
        heartbeat: float = HEARTBEAT,
        controls: tuple[str, ...] | None = None,
        defaults: Mapping[str, float] | None = None,
    ) -> None:
        self.backend: Backend = _as_backend(robot)
        self.robot = robot
        self.robot_name = name
        self.capabilities = capabilities
        self.workspace_reply = dict(workspace or {"statement": "not stated"})
        if controls is None:
            controls = robot.controls if isinstance(robot, Robot) else PAPER
        unknown = [c for c in (*controls, *(defaults or {})) if c not in CONTROLS]
        if unknown or not set(PAPER) <= set(controls):
            raise ValueError(
                f"a robot server's controls are the paper's five and others of "
                f"{', '.join(CONTROLS)}; got {', '.join(controls)}"
            )
        self.controls = tuple(c for c in CONTROLS if c in controls)
        self.defaults = dict(defaults or {})
        stated = self.workspace_reply.get("ranges")
        stated = stated if isinstance(stated, dict) else {}
        self.control_ranges: dict[str, tuple[float, float]] = {}
        """Each control's range in version 3's `hello`: the workspace's, else its limits."""
        for name in self.controls:
            span = stated.get(name)
            low, high = (
                (span[0], span[1])
                if isinstance(span, list | tuple) and len(span) == 2
                else (
                    CONTROLS[name].low,
                    CONTROLS[name].high,
                )
            )
            self.control_ranges[name] = (float(low), float(high))
        self.firmware = firmware
        self.adapter = adapter or _adapter()
        self.versions = versions
        self.strict = strict
        self.max_connections = max_connections
        self.record = KeyRecord(record_size, journal)
        self.instance = uuid.uuid4().hex
        """This server's identity, fresh each time one starts: with a volatile record, a
        client that sees another instance knows the keys it sent before are forgotten."""
        self.send_timeout = send_timeout
        self.idle_timeout = idle_timeout
        self.heartbeat = heartbeat
        self.robot_lock = threading.Lock()
        self.stopping = False
        """Set by `stop_handovers`: a handover asked from then on is cancelled unbegun."""
        self._running: set[HandoverControl] = set()
        self._answering = 0  # requests whose reply is not yet sent (`answer_begins`)
        self._connections: set[socket.socket] = set()
        self._connections_lock = threading.Lock()
        self._answered = threading.Condition(self._connections_lock)
        super().__init__((host, port), _Handler)

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        shown = host.decode() if isinstance(host, bytes) else str(host)
        return f"tcp://[{shown}]:{port}" if ":" in shown else f"tcp://{shown}:{port}"

    def track(self, sock: socket.socket, open_: bool) -> bool:
        """Count a connection in (False when the server is full) or out."""
        with self._connections_lock:
            if not open_:
                self._connections.discard(sock)
                return True
            if len(self._connections) >= self.max_connections:
                return False
            self._connections.add(sock)
            return True

    @property
    def connections(self) -> int:
        with self._connections_lock:
            return len(self._connections)

    def stop_handovers(self, wait: float = STOP_WAIT) -> bool:
        """Cancel every handover in flight, as a client's cancel does (a backend that
        `stops_mid_handover` stops the arm where it is), and answer any asked later cancelled
        before it begins; then wait up to `wait` s for the arm to be free. What a Ctrl-C at the
        server does before it closes: the arm does not go on moving with nobody serving it.
        False when a handover was still running after `wait` s."""
        with self._connections_lock:
            self.stopping = True
            for control in self._running:
                control.cancel.set()
            return self._answered.wait_for(lambda: self._answering == 0, timeout=wait)

    def answer_begins(self) -> None:
        """A request is being answered: `stop_handovers` waits until its reply is sent."""
        with self._connections_lock:
            self._answering += 1

    def answer_ends(self) -> None:
        with self._connections_lock:
            self._answering -= 1
            self._answered.notify_all()

    def drop_connections(self) -> None:
        """Close every open connection at once, as a crashed server would."""
        with self._connections_lock:
            for sock in list(self._connections):
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)
                sock.close()
            self._connections.clear()

    # -- replies --------------------------------------------------------------------------------

    def reply_to(self, message: dict[str, Any], conn: Connection | None = None) -> dict[str, Any]:
        """The reply to one request (plain data: the handler frames it).

        `conn` carries the connection's negotiated version; a connection that has not said
        hello (or a direct call) speaks version 1, unless the server is strict."""
        rid = request_id(message)
        kind = message.get("type")
        version = conn.version if conn is not None else None
        try:
            if kind == "hello":
                return self._hello(rid, message, conn)
            if self.strict and version is None:
                return _error(rid, "hello_first", "say hello first (this server is strict)")
            speaks = version or 1
            if kind == "workspace":
                return {"id": rid, "type": "workspace", **self.workspace_reply}
            if kind == "handover":
                return self._handover(rid, message, speaks, conn)
            if kind == "cancel" and speaks >= 2:
                return self._cancel(rid, message, conn)
        except ProtocolViolationError as exc:
            return _error(rid, "bad_request", str(exc))
        return _error(rid, "unknown_type", f"unknown request type {str(kind)[:40]!r}")

    def _hello(
        self, rid: int | None, message: dict[str, Any], conn: Connection | None
    ) -> dict[str, Any]:
        version = message.get("protocol")
        if version not in self.versions or isinstance(version, bool):
            return {
                "id": rid,
                "type": "error",
                "error": "unsupported_version",
                "message": f"this server speaks robot protocol "
                f"{' and '.join(map(str, self.versions))}, not {str(version)[:20]!r}",
                "supported": list(self.versions),
            }
        if conn is not None:
            conn.version = version
        reply: dict[str, Any] = {
            "id": rid,
            "type": "hello",
            "protocol": version,
            "robot": self.robot_name,
            "capabilities": list(self.capabilities) + (["progress"] if version >= 2 else []),
        }
        if version >= 2:
            reply |= {
                "firmware": self.firmware,
                "adapter": self.adapter,
                "echo": list(self.controls if version >= 3 else PARAMETERS),
                "workspace": self.workspace_reply,
                "record": "durable" if self.record.durable else "volatile",
                "instance": self.instance,
            }
        if version >= 3:
            reply["controls"] = controls_to_wire(self.control_ranges)
        return reply

    def _handover(
        self, rid: int | None, message: dict[str, Any], version: int, conn: Connection | None
    ) -> dict[str, Any]:
        names = self.controls if version >= 3 else PARAMETERS
        params = params_from_wire(
            message.get("params"), names=names, defaults=self.defaults, exact=version >= 3
        )
        person = person_from_wire(message.get("person"))
        payload = payload_from_wire(message.get("object")) if version >= 3 else None
        seed = message.get("seed")
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ProtocolViolationError(f"seed: expected an integer, got {str(seed)[:40]!r}")
        outside = within_ranges(params, self.workspace_reply.get("ranges"))
        if outside is None and version >= 3:
            spans = {name: list(span) for name, span in self.control_ranges.items()}
            outside = within_ranges(params, spans, self.controls)
        if outside is not None:
            raise ProtocolViolationError(outside)
        if version < 2:
            request = HandoverRequest(params, person, seed)
            with self.robot_lock:
                try:
                    result = self.backend.run(request, HandoverControl())
                except Exception as exc:  # the robot's own trouble: reported, not fatal
                    return _error(rid, "robot_error", f"{type(exc).__name__}: {exc}")
            return {"id": rid, "type": "result", "result": result_to_wire(result)}
        key = handover_key(message.get("key"))
        fp = fingerprint(message, params, self.defaults)
        entry, mine = self.record.claim(key, fp)
        if entry.fingerprint != fp:
            return _error(rid, "key_conflict", f"key {key!r} was used for another handover")
        if not mine:  # asked again: never run twice
            entry.done.wait()
            if entry.lost or entry.result is None:
                wire = result_to_wire(
                    unknown_result(
                        params, "started before the server restarted; its end is unknown"
                    )
                )
            else:
                wire = entry.result
            return _result(rid, key, params_to_wire(params, names), wire, repeated=True)
        control = HandoverControl()
        with self._connections_lock:
            self._running.add(control)
            if self.stopping:
                control.cancel.set()
        if conn is not None:
            conn.inflight = (key, control)
            control.report = lambda activity: conn.send(
                {"id": rid, "type": "progress", "key": key, "activity": activity}
            )
        try:
            request = HandoverRequest(params, person, seed, key, payload=payload)
            wire = result_to_wire(self._run(request, control))
        finally:
            with self._connections_lock:
                self._running.discard(control)
            if conn is not None:
                conn.inflight = None
        self.record.finish(key, entry, wire)
        return _result(rid, key, params_to_wire(params, names), wire, repeated=False)

    def _run(self, request: HandoverRequest, control: HandoverControl) -> HandoverResult:
        with self.robot_lock:
            if control.cancelled():  # before the arm was free (or the server is stopping)
                return cancelled_result(request.params)
            stop = self.backend.safety()
            if stop is not None:
                return stopped_result(request.params, stop)
            try:
                return self.backend.run(request, control)
            except SafetyStopError as exc:
                return stopped_result(request.params, exc.stop)
            except Exception as exc:  # the arm's state is not known: not safe to go on
                return stopped_result(
                    request.params, SafetyStop("controller_fault", f"{type(exc).__name__}: {exc}")
                )

    def _cancel(
        self, rid: int | None, message: dict[str, Any], conn: Connection | None
    ) -> dict[str, Any]:
        key = handover_key(message.get("key"))
        inflight = conn.inflight if conn is not None else None
        if inflight is not None and inflight[0] == key:
            inflight[1].cancel.set()
            version = (conn.version if conn is not None else None) or 1
            finishes = not self.backend.stops_mid_handover and version >= 3
            state = "finishing" if finishes else "stopping"
        else:
            state = "not_running"
        return {"id": rid, "type": "cancel", "key": key, "state": state}


def _result(
    rid: int | None, key: str, applied: dict[str, float], wire: dict[str, Any], *, repeated: bool
) -> dict[str, Any]:
    return {
        "id": rid,
        "type": "result",
        "key": key,
        "applied": applied,
        "repeated": repeated,
        "result": wire,
    }


def _as_backend(robot: Backend | Robot) -> Backend:
    return RobotBackend(robot) if isinstance(robot, Robot) else robot


def _error(rid: Any, code: str, message: str) -> dict[str, Any]:
    return {"id": rid, "type": "error", "error": code, "message": message}


def _adapter() -> str:
    from opto_cli import __version__

    return f"opto {__version__} reference server"


class _Handler(socketserver.BaseRequestHandler):
    server: RobotServer

    def handle(self) -> None:
        sock: socket.socket = self.request
        if not self.server.track(sock, True):
            with contextlib.suppress(OSError):
                sock.settimeout(1.0)
                sock.sendall(
                    encode(
                        _error(
                            None,
                            "too_many_connections",
                            f"this server takes {self.server.max_connections} connections at once",
                        )
                    )
                )
            return
        conn = Connection(sock)
        sock.settimeout(min(self.server.send_timeout, self.server.idle_timeout))
        try:
            self._serve(conn, sock)
        finally:
            if conn.inflight is not None:  # the client went away mid-handover: stop the arm
                conn.inflight[1].cancel.set()
            if conn.worker is not None:
                conn.worker.join()
            conn.close()
            self.server.track(sock, False)

    def _serve(self, conn: Connection, sock: socket.socket) -> None:
        buffer = b""
        last = time.monotonic()
        while not conn.closed:
            newline = buffer.find(b"\n")
            if newline < 0:
                if len(buffer) > MAX_LINE:
                    conn.send(_error(None, "bad_json", f"line longer than {MAX_LINE} bytes"))
                    return
                try:
                    chunk = sock.recv(65536)
                except TimeoutError:
                    if not conn.running and time.monotonic() - last > self.server.idle_timeout:
                        return
                    continue
                except OSError:
                    return  # the client went away
                if not chunk:
                    return
                buffer += chunk
                last = time.monotonic()
                continue
            line, buffer = buffer[: newline + 1], buffer[newline + 1 :]
            if len(line) > MAX_LINE + 1:
                conn.send(_error(None, "bad_json", f"line longer than {MAX_LINE} bytes"))
                return
            if not line.strip():
                continue
            try:
                message = decode(line)
            except ProtocolViolationError as exc:
                conn.send(_error(None, "bad_json", str(exc)))
                continue
            self._dispatch(conn, message)

    def _dispatch(self, conn: Connection, message: dict[str, Any]) -> None:
        if message.get("type") == "handover" and (conn.version or 0) >= 2:
            if conn.running:
                conn.send(
                    _error(request_id(message), "busy", "a handover is running on this connection")
                )
                return
            if conn.worker is not None:
                conn.worker.join()  # its reply is out: only its last steps are left
            conn.running = True
            conn.worker = threading.Thread(
                target=self._handover, args=(conn, message), name="handover", daemon=True
            )
            self.server.answer_begins()  # ended by the worker once its reply is sent
            conn.worker.start()
            return
        self.server.answer_begins()
        try:
            conn.send(self.server.reply_to(message, conn))
        finally:
            self.server.answer_ends()

    def _handover(self, conn: Connection, message: dict[str, Any]) -> None:
        """A version-2 handover's worker (`answer_begins` counted it in)."""
        try:
            self._handover_reply(conn, message)
        finally:
            self.server.answer_ends()

    def _handover_reply(self, conn: Connection, message: dict[str, Any]) -> None:
        """A version-2 handover: its reply, with a progress message every heartbeat meanwhile."""
        done = threading.Event()
        rid = request_id(message)
        key = message.get("key")

        def beat() -> None:
            started = time.monotonic()
            while not done.wait(self.server.heartbeat):
                if conn.inflight is not None:
                    conn.send(
                        {
                            "id": rid,
                            "type": "progress",
                            "key": key,
                            "elapsed": round(time.monotonic() - started, 3),
                        }
                    )

        heart = threading.Thread(target=beat, name="heartbeat", daemon=True)
        heart.start()
        try:
            reply = self.server.reply_to(message, conn)
        except Exception as exc:  # never leave a request unanswered
            reply = _error(rid, "robot_error", f"{type(exc).__name__}: {exc}")
        finally:
            done.set()
        heart.join()
        conn.running = False  # before the reply: the client may send the next one at once
        conn.send(reply)


def default_journal(port: int) -> Path | None:
    """Where `opto robot serve` and `ros-bridge` keep their record of keys unless told: the
    user's state folder (`$XDG_STATE_HOME`, else ~/.local/state), `opto/robot-journal-PORT.jsonl`;
    None for port 0 (a server on a port picked afresh is never reached again after a restart)."""
    if port == 0:
        return None
    state = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    folder = Path(state) / "opto"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OptoError(
            f"cannot make {folder} for the handover journal ({exc.strerror or exc})",
            hint="Give one with --journal FILE (or run without one: --no-journal).",
        ) from None
    return folder / f"robot-journal-{port}.jsonl"


SHUTDOWN_POLL = 0.05
"""Seconds between a threaded server's looks for `shutdown()` (socketserver's 0.5 s was half
a second of every test that stops one)."""


def serve_in_thread(server: RobotServer) -> threading.Thread:
    """Run `server` in a daemon thread (tests, embedding); stop it with `server.shutdown()`,
    heard within `SHUTDOWN_POLL`."""
    thread = threading.Thread(
        target=server.serve_forever, args=(SHUTDOWN_POLL,), name="robot-server", daemon=True
    )
    thread.start()
    return thread


def simulated_workspace() -> dict[str, Any]:
    """What the simulated Sawyer says of its workspace."""
    from opto_cli.robot.controls import PAPER
    from opto_cli.robot.ranges import PARAMETER_LIMITS

    return {
        "ranges": {
            name: [low, high] for name, (low, _, high) in PARAMETER_LIMITS.items() if name in PAPER
        },
        "statement": "positions inside these bounds may still be out of the arm's reach: such "
        "a handover fails no_trajectory (the target not reached within reach_tolerance)",
    }
