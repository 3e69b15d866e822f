"""The cell's local processes: sim drivers, the safety monitor, a scripted person; each a real OS process.

They are started with the same Python, connect to the runtime's loopback session, log to the
run record, and are ended with SIGTERM (each stops its device first) then SIGKILL if they hang.

However the runtime ends — kill -9 included — none outlives it: each child asks the kernel for
SIGTERM when its parent dies (``die_with_parent``, Linux ``PR_SET_PDEATHSIG``) and so stops its
device and exits as on an ordinary shutdown. A runtime that hangs instead of dying (its process
stopped, its zenoh session gone past the lease) sends no signal: each child is told the runtime's
liveliness token (``RUNTIME_ALIVE_ENV``) and, once that token goes, ends as on SIGTERM
(``end_with_runtime``) — a driver stops its device first — while the safety monitor stops the
cell. Nobody is left supervising such a run, so nothing of it may go on.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn


PARENT_ENV = "DRAPECELL_PARENT_PID"  # set for every child: the runtime's pid, which it must outlive never
PR_SET_PDEATHSIG = 1  # linux/prctl.h
RUNTIME_ALIVE_ENV = "DRAPECELL_RUNTIME_ALIVE"  # set for every child: the runtime's liveliness token key
RUNTIME_GONE_GRACE_S = 0.5  # a child ends once the runtime's token stayed gone this long (RuntimeWatch)


def die_with_parent() -> str:
    """In a child the runtime started: be sent SIGTERM when the runtime dies; exit at once if it
    already has (it died between our fork and this call). '' when not a runtime's child or not
    on Linux; else what was arranged, for the log. Call it first thing in the child's main."""
    expected = os.environ.pop(PARENT_ENV, None)  # not inherited further: a grandchild has another parent
    if not expected:
        return ""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
            return f"parent-death signal not available (errno {ctypes.get_errno()})"
    except (OSError, AttributeError):
        return "parent-death signal not available on this system"
    if str(os.getppid()) != expected:  # the parent went before the kernel could be asked
        os._exit(0)
    return f"ends with its parent (pid {expected})"


def leave_at_once(code: int = 0) -> NoReturn:
    """End this process now, without closing its zenoh session: once the runtime that was the
    session's hub hangs, closing waits about 10 s for it (measured), and a process of a vanished
    runtime must be gone within 2 s. Call it only when what matters is done (a driver's device
    stopped and its last state published); the kernel closes the sockets, so peers see it go."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


class RuntimeWatch:
    """Calls ``on_gone(reason)`` once when the runtime's liveliness token, after it was seen, goes
    and stays gone ``RUNTIME_GONE_GRACE_S``: the runtime died, or hangs and its zenoh lease
    expired. Holds the bus subscription.

    Why the grace: a runtime held off the CPU past the lease (measured on a loaded machine) loses
    its token at the peers and has it back within about 0.5 s of running again; ending a cell's
    drivers for that would fail a run the monitor's stop had already made safe. A dead runtime's
    children get SIGTERM from the kernel at once (``die_with_parent``), without this wait.
    """

    def __init__(self, bus, key: str, on_gone: Callable[[str], None], grace_s: float = RUNTIME_GONE_GRACE_S) -> None:
        self.key, self._on_gone, self.grace_s = key, on_gone, grace_s
        self._seen = self._present = False
        self.gone = False  # the token went and stayed gone (after it was seen)
        self._lock = threading.Lock()
        self._timer: threading.Timer | None = None
        self._handle = bus.watch_alive(key, self._on_change)

    def _on_change(self, _key: str, alive: bool) -> None:
        with self._lock:
            self._present = alive
            if alive:
                self._seen = True
                if self._timer is not None:
                    self._timer.cancel()
                    self._timer = None
                return
            if not self._seen or self.gone or self._timer is not None:
                return
            self._timer = threading.Timer(self.grace_s, self._expire)
            self._timer.daemon = True
            self._timer.start()

    def _expire(self) -> None:
        with self._lock:
            self._timer = None
            if self._present or self.gone:
                return
            self.gone = True
        self._on_gone(
            f"the runtime that started this process vanished ({self.key}: token withdrawn or lease expired, "
            f"not back within {self.grace_s:.1f} s)"
        )

    def close(self) -> None:
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
        self._handle.close()


def end_with_runtime(bus, stop: threading.Event, what: str) -> RuntimeWatch | None:
    """In a child the runtime started: set ``stop`` (the process then ends as on SIGTERM, a driver
    stopping its device first) when the runtime's liveliness token goes. None when not started by
    a runtime. ``what`` names the process in the line it logs."""
    key = os.environ.pop(RUNTIME_ALIVE_ENV, "")  # not inherited further: a grandchild has another runtime
    if not key:
        return None

    def gone(reason: str) -> None:
        print(f"{what}: {reason}: stopping and exiting", file=sys.stderr, flush=True)
        stop.set()

    return RuntimeWatch(bus, key, gone)


@dataclass
class Child:
    name: str
    process: subprocess.Popen
    log: Path

    def tail(self, lines: int = 5) -> str:
        try:
            text = self.log.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(text[-lines:])


class Processes:
    def __init__(self, log_dir: Path, runtime_alive: str = "") -> None:
        self.log_dir = log_dir
        self.runtime_alive = runtime_alive  # the runtime's liveliness token key, told to every child
        self.children: list[Child] = []

    def start(self, name: str, cli_args: list[str], env: dict[str, str] | None = None) -> Child:
        """A `drapecell …` command as a child process."""
        return self.start_module(name, "drapecell.core.cli", cli_args, env)

    def start_module(self, name: str, module: str, args: list[str], extra_env: dict[str, str] | None = None) -> Child:
        """``python -m module args…`` as a child process (e.g. the safety monitor skill). The module
        must call ``die_with_parent()`` first; the parent-death signal fires when the *thread*
        that started the child ends, so start children from a thread that lives as long as the run."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log = self.log_dir / f"{name}.log"
        handle = open(log, "w", encoding="utf-8")
        env = {**os.environ, "PYTHONUNBUFFERED": "1", PARENT_ENV: str(os.getpid()), **(extra_env or {})}
        if self.runtime_alive:
            env[RUNTIME_ALIVE_ENV] = self.runtime_alive
        process = subprocess.Popen(
            [sys.executable, "-m", module, *args],
            stdout=handle,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
        )
        handle.close()
        child = Child(name, process, log)
        self.children.append(child)
        return child

    def first_dead(self) -> str:
        """'' while every child runs; else which one exited, with the end of its log."""
        for child in self.children:
            code = child.process.poll()
            if code is not None:
                return f"{child.name} exited with code {code}: {child.tail()}"
        return ""

    def stop_all(self, timeout_s: float = 8.0) -> None:
        """Newest first, one at a time: drivers stop their devices while the heartbeat still runs."""
        for child in reversed(self.children):
            if child.process.poll() is None:
                child.process.send_signal(signal.SIGTERM)
            try:
                child.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                child.process.kill()
                child.process.wait(timeout=2.0)
