"""Several worker processes behind one port: ``mmintent serve --workers N``.

One service process answers on one core: its model thread and its event loop share one
interpreter, so a second core only helps a second process. With ``--workers N`` the parent
loads the model and binds the port once, then forks N workers. Each worker is the whole
service (its own event loop, model thread and micro-batcher, started by the app's lifespan
after the fork) and accepts connections from the one listening socket: the kernel hands each
new connection to a worker waiting for one. Forked after the load, the workers share the
model's memory pages (copy on write; the heap is frozen first, so that no worker's garbage
collector touches, and so copies, the objects of the load).

The parent supervises:
- A worker that dies (killed, out of memory) is replaced by a new fork of the loaded parent,
  so the port keeps answering; the connections that worker held are lost, as they would be
  if a single process died, and the others' are untouched.
- A worker that dies within ``QUICK_EXIT_S`` of its start, ``MAX_QUICK_EXITS`` times in a row,
  stops the service with an error: something is wrong with every fork, and starting more
  would only loop.
- SIGTERM or SIGINT (Ctrl-C) to the parent stops every worker gracefully (uvicorn finishes the
  requests it has begun and closes its connections), then the parent exits 0; a worker still
  running after ``STOP_TIMEOUT_S`` is killed.
- The workers run in a process group of their own, so Ctrl-C reaches them once, through the
  parent; on Linux each asks the kernel for SIGTERM should the parent die without stopping
  them (SIGKILL), so no worker outlives it holding the port.

Every limit is a worker's own (``--max-batch-items-in-flight`` caps each worker's batch
items), and ``/health`` reports the worker that answered it (``pid``, its own counts).
"""

from __future__ import annotations

import ctypes
import gc
import os
import signal
import socket
import sys
import time
from typing import Any, Callable

from mmintent.core.errors import MmintentError

MAX_WORKERS = 64
QUICK_EXIT_S = 10.0
MAX_QUICK_EXITS = 3
STOP_TIMEOUT_S = 30.0
LISTEN_BACKLOG = 2048
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def check_workers(workers: Any) -> int:
    """``workers`` as an int in 1..MAX_WORKERS, or a MmintentError saying what is expected."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise MmintentError(f"--workers must be a positive integer, got {workers!r}")
    if workers > MAX_WORKERS:
        raise MmintentError(f"--workers must be at most {MAX_WORKERS} (each worker is a process "
                            f"with the model's working memory), got {workers}")
    if workers > 1 and not hasattr(os, "fork"):
        raise MmintentError(f"--workers {workers} needs a system with fork(); "
                            "this one has none: serve with --workers 1")
    return workers


def listening_sockets(host: str, port: int, count: int) -> list[socket.socket]:
    """``count`` TCP sockets listening on one ``host:port`` (SO_REUSEPORT: the kernel spreads
    new connections over them), one a worker; with port 0, the port the first one got."""
    first = listening_socket(host, port, reuse_port=True)
    port = first.getsockname()[1]
    return [first] + [listening_socket(host, port, reuse_port=True) for _ in range(count - 1)]


def listening_socket(host: str, port: int, reuse_port: bool = False) -> socket.socket:
    """A TCP socket bound to ``host:port`` and listening (a worker's, or ``serve``'s probe of
    the address before it loads anything); a MmintentError naming the address where it
    cannot be."""
    if not 0 <= port <= 65535:
        raise MmintentError(f"--port must be in 0..65535, got {port}")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as error:
        raise MmintentError(f"--host {host!r} cannot be resolved: {error.strerror}") from None
    family, kind, proto, _, address = infos[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if reuse_port:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        sock.bind(address)
        sock.listen(LISTEN_BACKLOG)
    except OSError as error:
        sock.close()
        raise MmintentError(f"cannot listen on {host}:{port}: {error.strerror or error}") from None
    sock.set_inheritable(True)
    return sock


def _die_with_parent(parent: int) -> None:
    """Ask the kernel (Linux) for SIGTERM when the parent dies; exit now if it already has."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the parent's stop is the only way out
        pass
    if os.getppid() != parent:
        os._exit(0)


def _worker(app: Any, sock: socket.socket, parent: int) -> None:
    """The forked child: the whole service on the shared socket, until it is stopped."""
    code = 0
    try:
        os.setpgid(0, 0)
        for number in (signal.SIGTERM, signal.SIGINT):
            signal.signal(number, signal.SIG_DFL)  # uvicorn installs its own when it runs
        _die_with_parent(parent)
        import uvicorn

        config = uvicorn.Config(app, log_level="info", access_log=False)
        uvicorn.Server(config).run(sockets=[sock])
    # a worker must never return into the parent's code, whatever it raised
    except BaseException as error:  # noqa: BLE001
        print(f"mmintent: worker {os.getpid()} failed: {type(error).__name__}: {error}",
              file=sys.stderr, flush=True)
        code = 1
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


class Supervisor:
    """Forks a copy of ``app`` on each of ``socks`` (``listening_sockets``) and keeps one
    running on each until told to stop (``run``). The parent holds the sockets open, so the
    connections that reach a worker's socket while it is being replaced wait in the
    kernel's queue for the new worker instead of being refused."""

    def __init__(self, app: Any, socks: list[socket.socket],
                 say: Callable[[str], None] | None = None) -> None:
        self.app, self.socks = app, socks
        check_workers(len(socks))
        self.say = say or (lambda message: print(f"mmintent: {message}", flush=True))
        self.started: dict[int, tuple[int, float]] = {}  # pid -> (its socket, its start)
        self.stopping = False
        self.quick_exits = 0
        self.parent = os.getpid()  # the supervising process, whose death stops the workers

    def _fork(self, index: int) -> None:
        pid = os.fork()
        if pid == 0:
            _worker(self.app, self.socks[index], self.parent)
        self.started[pid] = (index, time.monotonic())

    def _stop(self, signum: int, frame: Any) -> None:
        if not self.stopping:
            self.say(f"stopping {len(self.started)} workers ({signal.Signals(signum).name})")
        self.stopping = True
        self._signal_all(signal.SIGTERM)

    def _signal_all(self, number: int) -> None:
        for pid in list(self.started):
            try:
                os.kill(pid, number)
            except ProcessLookupError:
                pass

    def run(self) -> int:
        """Start the workers, replace those that die, and return the exit code once stopped:
        0 after SIGTERM or SIGINT, 1 when workers keep dying at start."""
        gc.collect()
        gc.freeze()  # the load's objects stay shared: no collection in a worker copies them
        previous = {number: signal.signal(number, self._stop)
                    for number in (signal.SIGTERM, signal.SIGINT)}
        code = 0
        try:
            for index in range(len(self.socks)):
                self._fork(index)
            while self.started:
                pid, status = os.wait()
                worker = self.started.pop(pid, None)
                if worker is None or self.stopping:
                    continue
                index, began = worker
                lived = time.monotonic() - began
                self.say(f"worker {pid} exited ({_describe(status)}) after {lived:.1f} s; "
                         "starting another")
                self.quick_exits = self.quick_exits + 1 if lived < QUICK_EXIT_S else 0
                if self.quick_exits >= MAX_QUICK_EXITS:
                    self.say(f"{MAX_QUICK_EXITS} workers in a row exited within "
                             f"{QUICK_EXIT_S:.0f} s of their start: stopping the service")
                    self.stopping, code = True, 1
                    self._signal_all(signal.SIGTERM)
                    continue
                self._fork(index)
        finally:
            self._wait_or_kill()
            for number, handler in previous.items():
                signal.signal(number, handler)
            gc.unfreeze()
        return code

    def _wait_or_kill(self) -> None:
        """Wait up to STOP_TIMEOUT_S for the workers left, then kill them."""
        deadline = time.monotonic() + STOP_TIMEOUT_S
        while self.started and time.monotonic() < deadline:
            for pid in list(self.started):
                done, _ = os.waitpid(pid, os.WNOHANG)
                if done:
                    self.started.pop(pid)
            time.sleep(0.05)
        if self.started:
            self.say(f"killing {len(self.started)} workers still running after "
                     f"{STOP_TIMEOUT_S:.0f} s")
            self._signal_all(signal.SIGKILL)
            for pid in list(self.started):
                os.waitpid(pid, 0)
                self.started.pop(pid)


def _describe(status: int) -> str:
    if os.WIFSIGNALED(status):
        return f"killed by {signal.Signals(os.WTERMSIG(status)).name}"
    return f"exit code {os.waitstatus_to_exitcode(status)}"
