"""Start and stop LinuxCNC on a machine configuration, without a screen, from Python.

LinuxCNC's shared memory and NML channels are per machine: one LinuxCNC runs at a time. This module
holds a lock file for the whole run (a second start waits for it, then refuses with the reason), and
never lets the `linuxcnc` script clean up an instance it did not start. As root, LinuxCNC refuses to run
unless RTAPI_UID names a fallback user and RTAPI_FIFO_PATH is in a directory that user can write: both
are set here (the user `nobody`, a directory of its own under the temporary directory).
"""

from __future__ import annotations

import contextlib
import fcntl
import importlib
import os
import pwd
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import IO, Any

from hexapod_ros.core.controller.linuxcnc_health import GONE_STATES, ROLES, LinuxCncParts, Part
from hexapod_ros.core.errors import HexapodError

#: the machine-wide lock this module holds while its LinuxCNC runs (LinuxCNC's own is /tmp/linuxcnc.lock)
LOCK_FILE = Path("/tmp/hexapod_ros_linuxcnc.lock")
LINUXCNC_LOCK = Path("/tmp/linuxcnc.lock")
RUN_MARK = "HEXAPOD_ROS_LINUXCNC_RUN"  # in the environment of every process of one run (LinuxCnc.processes)


class LinuxCncError(HexapodError):
    """LinuxCNC is missing, would not start, or reported an error."""


def modules() -> tuple[ModuleType, ModuleType]:
    """LinuxCNC's Python modules `linuxcnc` and `hal` (make setup links them into the venv)."""
    try:  # by name: they exist only where LinuxCNC is installed, and have no type information
        hal = importlib.import_module("hal")
        linuxcnc = importlib.import_module("linuxcnc")
    except ImportError as exc:
        raise LinuxCncError(f"LinuxCNC's Python modules do not import ({exc}): install linuxcnc-uspace and run "
                            "`make setup`") from None
    return linuxcnc, hal


def available() -> str:
    """'' when LinuxCNC can run here, else why not."""
    if shutil.which("linuxcnc") is None:
        return "the linuxcnc launcher is not installed (Debian: apt-get install linuxcnc-uspace; make setup does it)"
    try:
        modules()
    except LinuxCncError as exc:
        return str(exc)
    return ""


#: /proc/<pid>/stat kept open per pid (process_state reads it again in place: the driver asks every 20 ms)
_STAT_FILES: dict[int, int] = {}


def process_state(pid: int) -> str | None:
    """The state letter of process `pid` (R, S, D, Z, T, ...: /proc/<pid>/stat), None when there is none.

    The file stays open and is read again from its start: it belongs to the process it was opened for, so a
    pid reused by a new process after the first one was reaped still reads as gone."""
    fd = _STAT_FILES.get(pid)
    try:
        if fd is None:
            fd = _STAT_FILES[pid] = os.open(f"/proc/{pid}/stat", os.O_RDONLY | os.O_CLOEXEC)
        text = os.pread(fd, 1024, 0).decode("ascii", "replace")
    except OSError:
        if fd is not None:
            _STAT_FILES.pop(pid, None)
            os.close(fd)
        return None
    return text[text.rfind(")") + 2 :][:1] or None


def _ini_value(ini: str, section: str, key: str, default: str) -> str:
    """One value of a LinuxCNC INI file ('' file or no such key: `default`)."""
    try:
        lines = Path(ini).read_text(errors="replace").splitlines()
    except OSError:
        return default
    current = ""
    for line in lines:
        line = line.split("#", 1)[0].strip()
        if line.startswith("[") and line.endswith("]"):
            current = line[1:-1].strip()
        elif current == section and "=" in line:
            k, v = (t.strip() for t in line.split("=", 1))
            if k == key and v:
                return v.split()[0]
    return default


def find_parts(ini: str) -> LinuxCncParts:
    """The running processes of the (one) LinuxCNC of this machine: rtapi_app, linuxcncsvr, and the task and
    I/O controllers the INI names ([TASK]TASK, [EMCIO]EMCIO; milltask and io by default)."""
    want = {"rtapi": "rtapi_app", "server": "linuxcncsvr",
            "task": Path(_ini_value(ini, "TASK", "TASK", "milltask")).name[:15],
            "io": Path(_ini_value(ini, "EMCIO", "EMCIO", "io")).name[:15]}
    found: dict[str, list[int]] = {name: [] for name in want.values()}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            comm = (entry / "comm").read_text().strip()
        except OSError:
            continue
        if comm in found and process_state(int(entry.name)) not in (None, *GONE_STATES):
            found[comm].append(int(entry.name))
    parts = tuple(Part(role, name, max(found[name])) for role, name in want.items() if found[name])
    missing = tuple(f"{name} ({ROLES[role]})" for role, name in want.items() if not found[name])
    return LinuxCncParts(parts, ini, missing)


def running_linuxcnc_ini() -> str:
    """The INI file of the LinuxCNC running here, from its task controller's or server's command line."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"-ini" in argv[:-1] and Path(argv[0].decode(errors="replace")).name in ("milltask", "linuxcncsvr"):
            return argv[argv.index(b"-ini") + 1].decode(errors="replace")
    return ""


def _nml_keys(nml: Path = Path("/usr/share/linuxcnc/linuxcnc.nml")) -> list[int]:
    """The System V IPC keys of LinuxCNC's NML buffers (the `B ... SHMEM` lines of its NML file)."""
    keys: list[int] = []
    try:
        lines = nml.read_text(errors="replace").splitlines()
    except OSError:
        return [1001, 1002, 1003, 1004, 1005]
    for line in lines:
        f = line.split()
        if len(f) >= 10 and f[0] == "B" and f[2] == "SHMEM" and f[9].isdigit():
            keys.append(int(f[9]))
    return keys


def clear_stale_nml() -> None:
    """Remove the NML buffers' shared memory and semaphores a LinuxCNC that died left behind (only when no
    LinuxCNC runs). A semaphore left taken by a killed process makes the next LinuxCNC's buffers unusable (its
    error channel stays invalid: 'Error buffer invalid'); LinuxCNC's own clean-up removes the memory, not the
    semaphores."""
    if _running_linuxcnc():
        return
    for key in _nml_keys():
        for flag in ("-M", "-S"):
            subprocess.run(["ipcrm", flag, str(key)], capture_output=True, check=False)


def _running_linuxcnc() -> bool:
    out = subprocess.run(["pgrep", "-x", "linuxcncsvr"], capture_output=True, text=True, check=False)
    return out.returncode == 0


def _session_alive(sid: int) -> bool:
    return subprocess.run(["pgrep", "-s", str(sid)], capture_output=True, check=False).returncode == 0


@dataclass
class LinuxCnc:
    """One LinuxCNC run on `ini` (a written configuration), logging to `log_dir`. Use as a context manager
    or call start() / stop(). `stat` and `command` are LinuxCNC's own channels."""

    ini: Path
    log_dir: Path
    start_timeout: float = 60.0
    lock_timeout: float = 0.0  # s to wait for another hexapod_ros LinuxCNC run to end (0: refuse at once)
    keep_display: bool = False  # pass $DISPLAY on (a configuration written with a display)
    proc: subprocess.Popen[bytes] | None = None
    _lock: IO[str] | None = None
    _log: IO[bytes] | None = None
    _hal_component: Any = None
    lcnc: Any = None
    hal: Any = None
    stat: Any = None
    command: Any = None
    errors: Any = None
    started_in: float = 0.0
    _fifo_dir: Path | None = None
    env: dict[str, str] = field(default_factory=dict)
    _watched: LinuxCncParts | None = None

    def __enter__(self) -> LinuxCnc:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---------------------------------------------------------------- start / stop
    def _take_lock(self) -> None:
        """The machine-wide lock of one hexapod_ros LinuxCNC run. Held by another run: refused at once, naming
        it (its pid and INI), unless `lock_timeout` > 0 s, then waited for that long (Ctrl-C ends the wait: the
        sleep is short and a KeyboardInterrupt passes)."""
        self._lock = open(LOCK_FILE, "a+", encoding="utf-8")
        end = time.monotonic() + self.lock_timeout
        while True:
            try:
                fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= end:
                    self._lock.seek(0)
                    holder = self._lock.read().strip() or "another process"
                    self._lock.close()
                    self._lock = None
                    waited = f" after waiting {self.lock_timeout:.0f} s" if self.lock_timeout > 0 else ""
                    raise LinuxCncError(f"LinuxCNC is in use by {holder}{waited}: one LinuxCNC runs at a time on a "
                                        "machine; stop that run, or wait for it (--wait-for-linuxcnc S)") from None
                time.sleep(0.1)
        settle = time.monotonic() + 10.0  # one that is shutting down (its clean-up takes a moment)
        while _running_linuxcnc() and time.monotonic() < settle:
            time.sleep(0.1)
        if _running_linuxcnc():
            ini = running_linuxcnc_ini()
            pids = subprocess.run(["pgrep", "-x", "linuxcncsvr"], capture_output=True, text=True, check=False).stdout.split()
            self._release_lock()
            raise LinuxCncError(f"LinuxCNC is in use by pid {pids[0] if pids else '?'} ({ini or 'its INI unknown'}), "
                                "started outside hexapod_ros: stop it first; one LinuxCNC runs at a time (its shared "
                                "memory and NML channels are per machine)")
        self._lock.seek(0)
        self._lock.truncate()
        self._lock.write(f"pid {os.getpid()} ({self.ini.resolve()})\n")
        self._lock.flush()
        if LINUXCNC_LOCK.exists():  # stale (nothing runs): the script would ask or clean up; clear it here
            LINUXCNC_LOCK.unlink()
        clear_stale_nml()

    def _release_lock(self) -> None:
        if self._lock is not None:
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
            self._lock = None

    def _environment(self) -> dict[str, str]:
        env = dict(os.environ)
        # every process of this run inherits the mark: rtapi_app (the servo thread) and linuxcncsvr detach into
        # sessions of their own, so the launcher's session does not name them all (processes())
        env[RUN_MARK] = f"{os.getpid()}-{time.monotonic_ns()}"
        if not self.keep_display:  # a configuration without a screen; and the script asks no Tk question
            env.pop("DISPLAY", None)
        if os.geteuid() == 0:
            nobody = pwd.getpwnam("nobody")
            # its own directory right under the temporary directory: the fallback user must reach it (a log
            # directory under a root-only tree would not do)
            fifo_dir = Path(tempfile.mkdtemp(prefix="hexapod_ros_rtapi_"))
            os.chown(fifo_dir, nobody.pw_uid, nobody.pw_gid)
            self._fifo_dir = fifo_dir
            env["RTAPI_UID"] = str(nobody.pw_uid)
            env["RTAPI_FIFO_PATH"] = str(fifo_dir / "rtapi_fifo")
        return env

    def start(self) -> None:
        why = available()
        if why:
            raise LinuxCncError(why)
        if not self.ini.is_file():
            raise LinuxCncError(f"no LinuxCNC configuration at {self.ini}")
        self.lcnc, self.hal = modules()
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._take_lock()
        t0 = time.monotonic()
        try:
            self.env = self._environment()
            self._log = open(self.log_dir / "linuxcnc.log", "ab")
            self.proc = subprocess.Popen(["linuxcnc", "-r", str(self.ini.resolve())], cwd=self.ini.parent, env=self.env,
                                         stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT,
                                         start_new_session=True)
            end = t0 + self.start_timeout
            while True:
                if self.proc.poll() is not None:
                    raise LinuxCncError(f"LinuxCNC exited ({self.proc.returncode}) while starting: "
                                        f"{self.log_tail()}")
                # the channels are there once the launcher has started the display (every HAL file loaded,
                # the threads started). Polled before, linuxcnc.stat fails for good in this process (a
                # SystemError on every later poll), so it is made only then
                if self.stat is None and self._display_started():
                    self.stat = self.lcnc.stat()
                if self.stat is not None:
                    self.stat.poll()
                    if self.stat.task_state in (self.lcnc.STATE_ESTOP, self.lcnc.STATE_ESTOP_RESET,
                                                self.lcnc.STATE_ON):
                        break
                if time.monotonic() > end:
                    raise LinuxCncError(f"LinuxCNC not up after {self.start_timeout:.0f} s: {self.log_tail()}")
                time.sleep(0.1)
            self.command = self.lcnc.command()
            self.errors = self.lcnc.error_channel()
            self._hal_component = self.hal.component(f"hexapod-ros-{os.getpid()}")
            self._hal_component.ready()
        except BaseException:
            self.stop()
            raise
        self.started_in = time.monotonic() - t0

    def _display_started(self) -> bool:
        """The launcher has started the display: every HAL file is loaded and the servo thread runs."""
        out = subprocess.run(["pgrep", "-f", "-s", str(self.proc.pid if self.proc else 0), "hexapod_headless_display|"
                              "axis|gmoccapy|touchy|qtvcp|gscreen"], capture_output=True, check=False)
        return out.returncode == 0

    def stop(self, timeout: float = 30.0) -> None:
        """SIGTERM to the launcher's process group (its display ends, the script cleans up), then SIGKILL
        and LinuxCNC's own clean-up if it is still there after `timeout`."""
        proc, self.proc = self.proc, None
        self._watched = None
        self._hal_component = None
        self.stat = None
        if proc is not None and proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(10.0)
                subprocess.run(["halrun", "-U"], env=self.env or None, capture_output=True, check=False, timeout=30)
        if proc is not None:
            # the launcher has gone; its session's servers (linuxcncsvr, milltask, io, rtapi_app) go with its
            # clean-up a moment later: wait for them, then kill what is left of this run (and only of it)
            end = time.monotonic() + 15.0
            while _session_alive(proc.pid) and time.monotonic() < end:
                time.sleep(0.05)
            if _session_alive(proc.pid):
                subprocess.run(["pkill", "-KILL", "-s", str(proc.pid)], capture_output=True, check=False)
            # the servers in sessions of their own (rtapi_app, linuxcncsvr) end with the script's clean-up too
            while self.processes() and time.monotonic() < end:
                time.sleep(0.05)
            for pid in self.processes():
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        if self._log is not None:
            self._log.close()
            self._log = None
        if self._fifo_dir is not None:
            shutil.rmtree(self._fifo_dir, ignore_errors=True)
            self._fifo_dir = None
        self._release_lock()

    def processes(self) -> dict[int, str]:
        """Every process of this run, pid -> name: the launcher's session (milltask, io, the display) and the
        servers that detach from it (rtapi_app with the servo thread, linuxcncsvr), found by the run's mark in
        their environment. Empty when not running."""
        mark = self.env.get(RUN_MARK, "")
        if not mark:
            return {}
        want = f"{RUN_MARK}={mark}".encode()
        found: dict[int, str] = {}
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                if want in (entry / "environ").read_bytes().split(b"\0"):
                    found[int(entry.name)] = (entry / "comm").read_text().strip()
            except OSError:  # gone meanwhile, or not ours to read
                continue
        return found

    def lost(self) -> str:
        """'' while every part of this run runs (rtapi_app, linuxcncsvr, the task and I/O controllers), else
        which is not (core.controller.linuxcnc_health). '' when not started. The processes are found once (a
        scan of /proc), then only their states are read."""
        if self.proc is None:
            return ""
        if self._watched is None:
            procs = self.processes()
            found = []
            for role, name in (("rtapi", "rtapi_app"), ("server", "linuxcncsvr"), ("task", "milltask"), ("io", "io")):
                pids = [pid for pid, comm in procs.items() if comm == name]
                if not pids:
                    return f"{name}, {ROLES[role]}, is not running"
                found.append(Part(role, name, max(pids)))
            self._watched = LinuxCncParts(tuple(found), str(self.ini))
        return self._watched.lost(process_state)

    def drive_positions(self) -> list[float]:
        """The drives' encoders now (joint.N.motor-pos-fb, 6 values, m); [] when HAL does not answer."""
        try:
            return [float(self.hal.get_value(f"joint.{i}.motor-pos-fb")) * 1e-3 for i in range(6)]
        except Exception:  # HAL gone with its realtime process
            return []

    def servo_pid(self) -> int:
        """The process running LinuxCNC's servo thread (rtapi_app); LinuxCncError when it is not running."""
        pids = [pid for pid, name in self.processes().items() if name == "rtapi_app"]
        if len(pids) != 1:
            raise LinuxCncError(f"rtapi_app of this LinuxCNC run: found {len(pids)} processes")
        return pids[0]

    def log_tail(self, n: int = 15) -> str:
        path = self.log_dir / "linuxcnc.log"
        lines = path.read_text(errors="replace").splitlines() if path.exists() else []
        return " | ".join(ln.strip() for ln in lines[-n:] if ln.strip())

    # ---------------------------------------------------------------- machine
    def pin(self, name: str) -> float:
        """A HAL pin's or signal's value."""
        return float(self.hal.get_value(name))

    def check_errors(self) -> None:
        """LinuxCncError with LinuxCNC's newest error message, if it reported one."""
        msg = self.errors.poll()
        if msg:
            raise LinuxCncError(f"LinuxCNC: {msg[1]}")

    def _wait(self, done: Any, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while True:
            self.stat.poll()
            if done():
                return
            self.check_errors()
            if time.monotonic() > end:
                raise LinuxCncError(f"LinuxCNC: {what} not done in {timeout:.0f} s")
            time.sleep(0.001)

    def power_on_and_home(self, timeout: float = 30.0) -> None:
        """Reset the E-stop, switch the machine on and home every joint (absolute encoders: no motion)."""
        lc = self.lcnc
        self.command.state(lc.STATE_ESTOP_RESET)
        self.command.wait_complete()
        self.command.state(lc.STATE_ON)
        self.command.wait_complete()
        self._wait(lambda: self.stat.task_state == lc.STATE_ON, timeout, "switching on")
        self.command.mode(lc.MODE_MANUAL)
        self.command.wait_complete()
        self.command.home(-1)
        self.command.wait_complete()
        self._wait(lambda: all(self.stat.homed[:6]), timeout, "homing")

    def mdi(self, line: str, timeout: float = 60.0, target: Sequence[float] | None = None) -> None:
        """Run one MDI line and wait until motion is done and in position; with `target` (the world pose the
        line commands, X Y Z A B C in machine units), also until LinuxCNC's commanded pose is there."""
        lc = self.lcnc
        if self.stat.task_mode != lc.MODE_MDI:
            self.command.mode(lc.MODE_MDI)
            self.command.wait_complete()
        self.command.mdi(line)
        self.command.wait_complete()
        # done: the interpreter idle, nothing queued, motion in position, and the joints' commands unchanged
        # over three polls 1 ms apart (the flags alone can read 'done' in the moment before the line starts)
        last: list[tuple[float, ...]] = []

        def done() -> bool:
            last.append(tuple(j["output"] for j in self.stat.joint[:6]))
            del last[:-3]
            return (self.stat.state == lc.RCS_DONE and self.stat.interp_state == lc.INTERP_IDLE
                    and self.stat.queue == 0 and bool(self.stat.inpos) and len(last) == 3
                    and last[0] == last[1] == last[2]
                    and (target is None or max(abs(a - b) for a, b in zip(self.stat.position[:6], target, strict=False)) < 1e-6))

        self._wait(done, timeout, f"MDI '{line}'")
        self.check_errors()
