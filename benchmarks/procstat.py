"""What the kernel counts for a process, read from /proc: its CPU time and its context switches.
Shared by the benchmarks that measure other processes (run as scripts: this folder is on
sys.path)."""

from __future__ import annotations

import os

__all__ = ["context_switches", "cpu_s"]

_TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    """User + system CPU time of process ``pid``, all its threads [s] (utime and stime, fields 14
    and 15 of /proc/PID/stat). Raises OSError once the process is gone."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TICKS_PER_S


def context_switches(pid: int) -> int:
    """Voluntary + involuntary context switches of the threads ``pid`` has now (from
    /proc/PID/task/*/status; a thread that has exited is no longer counted, so a caller that
    samples until the process exits keeps the maximum). Raises OSError once the process is gone."""
    total = 0
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/status") as f:
                for line in f:
                    if line.startswith(("voluntary_ctxt_switches", "nonvoluntary_ctxt_switches")):
                        total += int(line.split()[1])
        except OSError:
            continue  # the thread exited between the listing and the read
    return total
