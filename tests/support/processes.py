"""The real processes tests start (``vehicle-sim``, ``arms-emulator``, ``companion``) and stop.

* :func:`stop_process`: the one way a test stops a process: a signal (SIGTERM by default), a
  bounded wait, then SIGKILL and a bounded reap; returns the exit code;
* :class:`ReadyProcess`: a command as a process whose stdout is read in a thread, waited for
  until a line says it is ready (its stdout lines and its stderr kept for the failure message);
  :class:`Proc`, the same for a console script of this venv (``BIN / script``);
* :func:`start_logged` / :func:`stop_session`: a process in its own session writing stdout and
  stderr to a log file (the e2e stack's), and its stop, which first resumes the whole group
  (a fault test may have SIGSTOPped it).

Nothing here waits on the wall clock for a result: the timeouts only bound a wait, so that a
broken process fails its test instead of hanging it.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

__all__ = ["BIN", "REPO", "Proc", "ReadyProcess", "start_logged", "stop_process", "stop_session"]

BIN = Path(sys.executable).parent  # the venv's console scripts
REPO = Path(__file__).resolve().parents[2]

KILL_REAP_S = 5.0  # a SIGKILLed process is reaped within this (it cannot refuse)


def stop_process(proc: subprocess.Popen | None, sig: int = signal.SIGTERM,
                 timeout_s: float = 10.0, *, resume: bool = False) -> int | None:
    """Stop ``proc`` unless it has exited: ``sig``, up to ``timeout_s`` for it to exit, then
    SIGKILL. ``resume``: SIGCONT first (a test may have SIGSTOPped it; a stopped process acts on
    no signal but SIGKILL). Returns its exit code (negative: the signal that ended it; None
    without a process)."""
    if proc is None:
        return None
    if proc.poll() is None:
        if resume:
            proc.send_signal(signal.SIGCONT)
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=KILL_REAP_S)
    return proc.returncode


class ReadyProcess:
    """``argv`` as a real process (text pipes, unbuffered Python), started and waited for until a
    stdout line contains ``ready`` (within ``timeout_s``; else it is killed and RuntimeError
    raised with its output). ``ready_s``: the monotonic time the line came."""

    def __init__(self, argv: Sequence[str], *, ready: str = "ready", timeout_s: float = 60.0) -> None:
        self.argv = list(argv)
        self.started_s = time.monotonic()
        self.proc = subprocess.Popen(
            self.argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
            text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.lines: list[str] = []
        self._q: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()
        self.ready_s = self.wait_line(ready, timeout_s)

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)
            self._q.put(line)

    def wait_line(self, text: str, timeout_s: float) -> float:
        """Block until a stdout line contains ``text``; returns the monotonic time it came."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                line = self._q.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                if time.monotonic() >= deadline or self.proc.poll() is not None:
                    err = self.stop(signal.SIGKILL)
                    raise RuntimeError(f"{self.argv} did not print {text!r} (rc {err}): "
                                       f"{''.join(self.lines)}{self.stderr()}") from None
                continue
            if text in line:
                return time.monotonic()

    def stderr(self) -> str:
        """Its stderr, once it has exited ("" while it runs: reading would block)."""
        if self.proc.poll() is None or self.proc.stderr is None:
            return ""
        return self.proc.stderr.read()

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
        """:func:`stop_process` on it; its exit code."""
        rc = stop_process(self.proc, sig, timeout_s)
        assert rc is not None
        return rc


class Proc(ReadyProcess):
    """One console script of this venv (``vehicle-sim``, ``arms-emulator``...) as a real process,
    waited for until it prints its ``ready`` line."""

    def __init__(self, script: str, *args: str, ready: str = "ready", timeout_s: float = 60.0) -> None:
        super().__init__([str(BIN / script), *args], ready=ready, timeout_s=timeout_s)


def start_logged(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    """``argv`` in a session of its own, stdout and stderr to ``log`` (its directory made)."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "wb") as f:
        return subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)


def stop_session(proc: subprocess.Popen[bytes] | None, sig: int = signal.SIGTERM) -> None:
    """Stop a process of :func:`start_logged`: SIGCONT to its whole process group first (a fault
    test may have stopped it), then :func:`stop_process`."""
    if proc is None or proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGCONT)
    except ProcessLookupError:  # the group has gone already
        pass
    stop_process(proc, sig)
