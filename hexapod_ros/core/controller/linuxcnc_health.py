"""Is the LinuxCNC under the driver alive? Its parts, what each one does for the legs, and the verdict.

A running LinuxCNC is several processes: `rtapi_app` runs the servo thread (motion, the stream, the drives'
commands), the task controller (`milltask`) carries every NML command (E-stop, machine on/off, MDI) to motion,
`io` closes the E-stop chain, and `linuxcncsvr` holds the NML channels. Killed, each fails differently: without
rtapi_app the legs freeze and nothing reports it; without the task the stream still moves the legs but no
E-stop or machine-off reaches motion (its `state()` call blocks for 5 s). The driver watches all of them, and
the servo thread's progress (the sampler's rows), and declares a FAULT naming the part that stopped.

Pure logic: the process table is read through a function (linuxcnc.process.process_state), so the verdict is
tested without LinuxCNC.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

#: what each part of LinuxCNC does for the legs, for the FAULT text
ROLES = {
    "rtapi": "the realtime process (servo thread: motion, the stream, the drives' commands)",
    "task": "the task controller (every E-stop, machine-off and MDI command goes through it)",
    "io": "the I/O controller (the E-stop chain)",
    "server": "the NML server (LinuxCNC's command and status channels)",
}
#: process states (the third field of /proc/<pid>/stat) of a process that has ended. A stopped process (T) is not
#: among them: a realtime thread descheduled for milliseconds is normal on a kernel without PREEMPT_RT; one that
#: stays stopped is caught by ServoProgress (no sampler row for its timeout)
GONE_STATES = {"Z": "has exited", "X": "has exited"}


@dataclass(frozen=True)
class Part:
    role: str  # a key of ROLES
    name: str  # the process name (comm)
    pid: int


@dataclass
class LinuxCncParts:
    """The processes of one running LinuxCNC, found when the driver connected."""

    parts: tuple[Part, ...] = ()
    ini: str = ""
    missing: tuple[str, ...] = field(default=())  # roles not found at connect (reported by describe())

    def lost(self, read_state: Callable[[int], str | None]) -> str:
        """'' while every part runs, else the first part that does not, named with its role and pid.
        `read_state(pid)`: the process's state letter, None when there is no such process."""
        for part in self.parts:
            state = read_state(part.pid)
            if state is None or state in GONE_STATES:
                how = "is gone" if state is None else GONE_STATES[state]
                return f"{part.name} (pid {part.pid}), {ROLES[part.role]}, {how}"
        return ""

    def describe(self) -> str:
        found = ", ".join(f"{p.name} {p.pid}" for p in self.parts) or "none"
        return found + (f"; not found: {', '.join(self.missing)}" if self.missing else "")


@dataclass
class ServoProgress:
    """The servo thread advances: the sampler records a row every period. A thread that has recorded nothing
    for `timeout` s (while its process still exists: a stopped or hung realtime thread) is a lost servo
    thread. Stalls of a few ms (a kernel without PREEMPT_RT) stay well inside it.

    The reader is a Python thread that can itself be held off for 100 ms and more (LinuxCNC's NML calls hold
    the GIL while they wait): the verdict is taken on a fresh look at the FIFO (`rows_waiting`: the sampler
    has recorded a row the reader has not read yet), never on the age of the last read alone."""

    timeout: float = 0.1
    last_row: float | None = None

    def rows(self, n: int, now: float) -> None:
        """The reader read n rows at `now` (s, monotonic)."""
        if n > 0 or self.last_row is None:
            self.last_row = now

    def reset(self, now: float) -> None:
        self.last_row = now

    def stalled(self, now: float, rows_waiting: bool) -> str:
        """'' while the servo thread advances, else why it is taken for lost."""
        if rows_waiting or self.last_row is None:
            self.last_row = now
            return ""
        if now - self.last_row <= self.timeout:
            return ""
        return (f"LinuxCNC's servo thread has not run for {(now - self.last_row) * 1e3:.0f} ms (no sampler row): "
                "the drives get no commands")
