"""Where simulated participants run: local processes (`process`) or a Ray cluster (`ray`).

`Engine` names the choice; `pool(engine)` opens a `Pool` that maps a module-level function
over argument tuples and hands back the results in argument order (as each one arrives,
`on_done(i, result)` hears it). The process pool is spawned `ProcessPoolExecutor` workers; the
Ray pool connects to `address` (Ray's own `auto` or `ray://host:port`) or, without one, starts
a local Ray with `workers` CPUs, and shuts down only a Ray it started.

Ray is imported here, inside `import_ray`, and nowhere at start-up: without it installed,
`--engine ray` is an `OptoError` that says how to install it.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import importlib.util
import itertools
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import get_context
from types import TracebackType
from typing import Any, Literal, TypeVar
from urllib.parse import urlsplit

from opto_cli.errors import OptoError

EngineName = Literal["process", "ray"]
ENGINES: tuple[EngineName, ...] = ("process", "ray")
RAY_INSTALL = "pip install -e '.[ray]'"

R = TypeVar("R")
T = TypeVar("T")


def process_pool(workers: int) -> ProcessPoolExecutor:
    """Spawned worker processes that never outlive the driver and leave Ctrl-C to it.

    Each worker asks the kernel to kill it when its parent dies (Linux `PR_SET_PDEATHSIG`), so
    a SIGKILLed or SIGTERMed `opto simulate` leaves no worker running; workers ignore SIGINT,
    so Ctrl-C reaches the driver alone, which stops cleanly with what finished kept.
    """
    return _ProcessPool(
        workers,
        mp_context=get_context("spawn"),
        initializer=_worker_start,
        initargs=(os.getpid(),),
    )


STOP_GRACE = 10.0
"""Seconds a worker has to pause its session after Ctrl-C before it is killed."""


class _ProcessPool(ProcessPoolExecutor):
    """On Ctrl-C in the driver, its workers get SIGTERM: a simulated session pauses cleanly
    (the session runner treats SIGTERM as Ctrl-C) and continues when the command is rerun."""

    def submit(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> Future[T]:
        return super().submit(_unless_stopped, fn, *args, **kwargs)

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> bool | None:
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt):
            processes = list((self._processes or {}).values())
            for process in processes:
                with contextlib.suppress(OSError):
                    process.terminate()
            # SIGTERM pauses a worker's session, or is noted between sessions (`_worker_start`):
            # each worker then ends its task, passes over what is queued and leaves at the
            # shutdown's sentinel. One still there after the grace (stuck) is killed.
            self.shutdown(wait=False, cancel_futures=True)
            deadline = time.monotonic() + STOP_GRACE
            for process in processes:
                process.join(max(0.0, deadline - time.monotonic()))
            killed = False
            for process in processes:
                if process.is_alive():
                    killed = True
                    with contextlib.suppress(OSError):
                        process.kill()
            hook = threading.excepthook
            if killed:  # the pool's manager thread then reports the lost worker: a traceback
                threading.excepthook = _quiet_manager(hook)
            try:
                self.shutdown(wait=True, cancel_futures=True)
            finally:
                threading.excepthook = hook
            return False
        return super().__exit__(exc_type, exc, tb)


def _quiet_manager(
    hook: Callable[[threading.ExceptHookArgs], Any],
) -> Callable[[threading.ExceptHookArgs], Any]:
    """`hook`, silent for the process pool's manager thread (whose worker was killed on
    purpose: what it would print is a traceback of that, under the driver's own message)."""

    def quiet(args: threading.ExceptHookArgs) -> Any:
        if type(args.thread).__name__ == "_ExecutorManagerThread":
            return None
        return hook(args)

    return quiet


class StoppedError(Exception):
    """A task the worker passed over: the driver was stopped (Ctrl-C) before it began."""


def _unless_stopped(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """`fn(*args, **kwargs)` in a worker, unless the driver has stopped it: a SIGTERM came
    between sessions (`_noted`) or paused this worker's session (`signals.STOPPED`)."""
    from opto_cli.session.signals import NOTED, STOPPED

    if NOTED or STOPPED:
        raise StoppedError("the run was stopped before this task began")
    return fn(*args, **kwargs)


def _noted(signum: int, frame: Any) -> None:
    """SIGTERM outside a running session: noted (`signals.NOTED`), never an exit in the middle
    of the pool's own work (a worker killed while sending its result back held the result
    queue's lock). A session opening meanwhile pauses as its loop starts."""
    from opto_cli.session.signals import NOTED

    NOTED.append(signal.Signals(signum).name)


def _worker_start(parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _noted)
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
    if os.getppid() != parent:  # the driver died before the request took effect
        os._exit(1)


def import_ray() -> Any:
    """The `ray` module, or an OptoError saying how to install it."""
    try:
        return importlib.import_module("ray")
    except ImportError:
        raise OptoError(
            "--engine ray needs Ray, which is not installed in this environment",
            hint=f"Install it: {RAY_INSTALL}   (or use --engine process)",
        ) from None


RAY_CLIENT_INSTALL = "pip install 'ray[client]'"


def check_ray_address(address: str | None) -> None:
    """OptoError for a `--address` Ray cannot use here, before anything runs.

    A `ray://` address is Ray's client, which needs the `ray[client]` extra (grpc); without it
    `ray.init` raises a bare ValueError deep inside Ray.
    """
    if address is None or not address.startswith("ray://"):
        return
    try:
        port = urlsplit(address).port
    except ValueError:
        port = None
    if port is None or not urlsplit(address).hostname:
        raise OptoError(
            f"--address {address!r} is not ray://HOST:PORT",
            hint="For example ray://127.0.0.1:10001, or auto for a cluster on this machine.",
        )
    if importlib.util.find_spec("grpc") is None:
        raise OptoError(
            f"--address {address} is a Ray client address, and the Ray client is not installed",
            hint=f"Install it: {RAY_CLIENT_INSTALL}   (or pass --address auto on the cluster's "
            "head node)",
        )


@dataclass(frozen=True)
class Engine:
    """Which engine, how many workers (local) and which Ray cluster (`address`, Ray only)."""

    name: EngineName = "process"
    workers: int = 1
    address: str | None = None

    def __post_init__(self) -> None:
        if self.name not in ENGINES:
            raise OptoError(f"unknown engine {self.name!r}; expected one of {', '.join(ENGINES)}")
        if self.workers < 1:
            raise OptoError(f"--workers must be at least 1, got {self.workers}")
        if self.address is not None and self.name != "ray":
            raise OptoError("--address is for --engine ray", hint="Add --engine ray.")


@contextmanager
def ray_session(engine: Engine) -> Iterator[Any]:
    """The `ray` module, connected: to `engine.address`, to a Ray already initialised in this
    process, or to a local Ray of `engine.workers` CPUs started here (and shut down after)."""
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        try:
            if engine.address:
                ray.init(address=engine.address, logging_level=logging.WARNING)
            else:
                ray.init(
                    num_cpus=engine.workers,
                    include_dashboard=False,
                    logging_level=logging.WARNING,
                    log_to_driver=False,
                )
        except ConnectionError as exc:
            raise OptoError(
                f"cannot reach the Ray cluster at {engine.address}: {exc}",
                hint="Start one (ray start --head) or check --address (auto, ray://host:10001).",
            ) from None
        started = True
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def ray_cpus(ray: Any) -> int:
    """CPUs of the connected Ray cluster (at least 1)."""
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


class Pool:
    """Maps a module-level function over argument tuples; results in argument order."""

    workers: int = 1
    label: str = ""

    def map(
        self,
        fn: Callable[..., R],
        args: Sequence[tuple[Any, ...]],
        on_done: Callable[[int, R], None] | None = None,
    ) -> list[R]:
        raise NotImplementedError


class SerialPool(Pool):
    """In this process, one call after another."""

    label = "1 process"

    def map(
        self,
        fn: Callable[..., R],
        args: Sequence[tuple[Any, ...]],
        on_done: Callable[[int, R], None] | None = None,
    ) -> list[R]:
        out = []
        for i, a in enumerate(args):
            out.append(fn(*a))
            if on_done:
                on_done(i, out[-1])
        return out


class ProcessPool(Pool):
    def __init__(self, executor: ProcessPoolExecutor, workers: int) -> None:
        self.executor = executor
        self.workers = workers
        self.label = f"{workers} processes"

    def map(
        self,
        fn: Callable[..., R],
        args: Sequence[tuple[Any, ...]],
        on_done: Callable[[int, R], None] | None = None,
    ) -> list[R]:
        futures = {self.executor.submit(fn, *a): i for i, a in enumerate(args)}
        results: dict[int, R] = {}
        try:
            for future in as_completed(futures):
                i = futures[future]
                results[i] = future.result()
                if on_done:
                    on_done(i, results[i])
        except BaseException:
            for future in futures:
                future.cancel()
            raise
        return [results[i] for i in range(len(args))]


class RayPool(Pool):
    def __init__(self, ray: Any, max_retries: int = 3) -> None:
        self.ray = ray
        self.workers = ray_cpus(ray)
        self.label = f"Ray, {self.workers} CPUs"
        self.max_retries = max_retries
        self._remote: dict[Callable[..., Any], Any] = {}

    def remote(self, fn: Callable[..., Any]) -> Any:
        if fn not in self._remote:
            self._remote[fn] = self.ray.remote(max_retries=self.max_retries, num_cpus=1)(fn)
        return self._remote[fn]

    def map(
        self,
        fn: Callable[..., R],
        args: Sequence[tuple[Any, ...]],
        on_done: Callable[[int, R], None] | None = None,
    ) -> list[R]:
        task = self.remote(fn)
        results: dict[int, R] = {}

        def start(i: int) -> Any:
            return task.remote(*args[i])

        for i, ref in ray_completed(self.ray, start, range(len(args)), 2 * self.workers):
            results[i] = self.ray.get(ref)
            if on_done:
                on_done(i, results[i])
        return [results[i] for i in range(len(args))]


def ray_completed(
    ray: Any, start: Callable[[T], Any], items: Iterable[T], window: int
) -> Iterator[tuple[T, Any]]:
    """`(item, ref)` for each item as its Ray task finishes, with at most `window` in flight.

    A caller that stops early (Ctrl-C, an error) cancels nothing: Ray 2.x can abort the driver
    when a cancel races a task's reply ("Tried to complete task that was not pending", seen in
    CI), so the few tasks in flight are left to finish unheard, or to end with a Ray started
    here. The window also keeps a large sweep from queueing every task at once.
    """
    queue = iter(items)
    flying = {start(item): item for item in itertools.islice(queue, max(1, window))}
    while flying:
        (ref,), _ = ray.wait(list(flying), num_returns=1)
        item = flying.pop(ref)
        for following in itertools.islice(queue, 1):
            flying[start(following)] = following
        yield item, ref


@contextmanager
def pool(engine: Engine, *, serial_below: int = 2) -> Iterator[Pool]:
    """A pool for `engine`: serial when a process engine has fewer than `serial_below` workers."""
    if engine.name == "ray":
        with ray_session(engine) as ray:
            yield RayPool(ray)
    elif engine.workers < serial_below:
        yield SerialPool()
    else:
        with process_pool(engine.workers) as executor:
            yield ProcessPool(executor, engine.workers)


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)
