"""The driver's link to a running LinuxCNC with the driver configuration (core.controller.linuxcnc_driver_config):
its NML channels (state, commands, errors), its HAL pins, and the sample stream in and out.

LinuxCNC's userspace-component rule applies: this process registers a HAL component, and LinuxCNC's
shutdown signals every component's process. Stop the driver before LinuxCNC (the launcher does).
"""

from __future__ import annotations

import fcntl
import os
import time
from pathlib import Path
from typing import IO, Any

import numpy as np

from hexapod_ros.core.controller.linuxcnc_driver_config import (
    COORDINATES,
    EOFFSET_SCALE_MM,
    SAMPLE_CFG,
    STALL_REARM_PIN,
    STALL_STATE_PIN,
    STALL_TRIP_PIN,
    STREAM_CFG,
)
from hexapod_ros.core.controller.linuxcnc_health import LinuxCncParts
from hexapod_ros.core.controller.linuxcnc_stream import counts_of  # noqa: F401  (its home is core; imported here by callers)
from hexapod_ros.core.types import FloatArray
from hexapod_ros.linuxcnc.process import LinuxCncError, find_parts, modules, process_state, running_linuxcnc_ini

#: held by the one joint_driver_linuxcnc of this machine while it is connected: a second driver on the same
#: LinuxCNC would write a second stream of samples into the same FIFO, two motions at once
DRIVER_LOCK = Path("/tmp/hexapod_ros_linuxcnc_driver.lock")


def _take_driver_lock() -> IO[str]:
    fh = open(DRIVER_LOCK, "a+", encoding="utf-8")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        holder = fh.read().strip() or "another process"
        fh.close()
        raise LinuxCncError(f"another joint_driver_linuxcnc ({holder}) drives this machine's LinuxCNC: one driver per "
                            "LinuxCNC (a second one would stream a second motion into the same FIFO)") from None
    fh.seek(0)
    fh.truncate()
    fh.write(f"pid {os.getpid()}\n")
    fh.flush()
    return fh


def _release(fh: IO[str] | None) -> None:
    if fh is not None and not fh.closed:
        fcntl.flock(fh, fcntl.LOCK_UN)
        fh.close()


#: stat.position's entries of the coordinates X Y Z U V W (the position has 9: X Y Z A B C U V W)
POSITION_INDEX = (0, 1, 2, 6, 7, 8)


class DriverLink:
    """One connection; not thread-safe (the node serialises)."""

    def __init__(self, timeout: float = 10.0) -> None:
        self.lcnc, self.hal = modules()
        self.timeout = timeout
        self._lock = _take_driver_lock()
        try:
            self._connect()
        except BaseException:
            self.close()
            raise

    def _connect(self) -> None:
        self.component: Any = None
        self.stream: Any = None
        self.samples: Any = None
        # the processes first: a LinuxCNC with a part missing is not touched (its HAL may be half gone)
        parts = find_parts(running_linuxcnc_ini())
        if parts.missing and len(parts.missing) < 4:
            raise LinuxCncError(f"LinuxCNC is not whole: {', '.join(parts.missing)} not running; stop it and start it "
                                "again (hexapod cell --controller linuxcnc does both)")
        try:  # HAL's shared memory: there only while LinuxCNC runs (a component attaches this process to it)
            self.component = self.hal.component(f"hexapod-driver-{os.getpid()}")
        except Exception as exc:
            raise LinuxCncError(f"LinuxCNC's HAL is not running here ({exc}): start LinuxCNC with the driver "
                                "configuration first (docs/linuxcnc.md)") from None
        if not self._pin_exists("streamer.0.pin.6") or not self._pin_exists("sampler.0.pin.12"):
            raise LinuxCncError("no LinuxCNC with the hexapod_ros driver configuration is running (HAL has no "
                                "streamer.0 of 7 pins / sampler.0 of 13): start one with `hexapod controller-config "
                                "linuxcnc-driver --out DIR` and `linuxcnc DIR/hexapod.ini` (docs/linuxcnc.md), or let "
                                "`hexapod cell --controller linuxcnc` start it")
        if not self._pin_exists(STALL_STATE_PIN):
            raise LinuxCncError("the running LinuxCNC's driver configuration has no stream guard (HAL has no "
                                f"{STALL_STATE_PIN}): it was written by an older hexapod_ros; write it again with "
                                "`hexapod controller-config linuxcnc-driver --out DIR` (docs/linuxcnc.md)")
        self._open_channels()
        try:
            self.component.ready()
            self.stream = self.hal.stream(self.component, self.hal.streamer_base, STREAM_CFG)
            self.samples = self.hal.stream(self.component, self.hal.sampler_base, SAMPLE_CFG)
        except Exception as exc:  # HAL's streams are not there (LinuxCNC half gone)
            raise LinuxCncError(f"LinuxCNC's sample streams do not open ({exc})") from None
        self.written = 0  # samples written since connecting
        #: the processes of the LinuxCNC this link drives, watched for as long as it is connected
        self.parts: LinuxCncParts = find_parts(str(getattr(self.stat, "ini_filename", "") or running_linuxcnc_ini()))
        if self.parts.missing:
            raise LinuxCncError(f"LinuxCNC is not whole: {', '.join(self.parts.missing)} not running; stop it and "
                                "start it again (hexapod cell --controller linuxcnc does both)")

    def _open_channels(self, tries: int = 20) -> None:
        """LinuxCNC's NML status, command and error channels, each checked by a first read (a channel opened
        while LinuxCNC's server is still setting up stays invalid: opened again, up to `tries` times)."""
        why = ""
        for _ in range(tries):
            try:
                self.stat = self.lcnc.stat()
                self.stat.poll()
                self.command = self.lcnc.command()
                self.errors = self.lcnc.error_channel()
                self.errors.poll()
                return
            except Exception as exc:  # linuxcnc.error: a channel is not (yet) there
                why = str(exc)
                time.sleep(0.1)
        raise LinuxCncError(f"LinuxCNC's NML channels do not answer ({why})")

    def _pin_exists(self, name: str) -> bool:
        try:
            self.hal.get_value(name)
        except Exception:  # RuntimeError: no such pin
            return False
        return True

    def close(self) -> None:
        """Leave LinuxCNC's HAL (so that LinuxCNC can stop or restart without signalling this process) and
        release the driver lock."""
        self.stream = None
        self.samples = None
        comp, self.component = self.component, None
        if comp is not None:
            try:
                comp.exit()
            except Exception:  # HAL already gone with LinuxCNC: nothing left to leave
                pass
        _release(self._lock)

    def lost(self) -> str:
        """'' while every process of this LinuxCNC runs, else the first one that does not (core.controller.
        linuxcnc_health)."""
        return self.parts.lost(process_state)

    # ---------------------------------------------------------------- pins
    def pins(self, template: str) -> FloatArray:
        """The six joints' values of a pin template ('joint.{}.motor-pos-fb'), mm -> m."""
        return np.array([float(self.hal.get_value(template.format(i))) for i in range(6)]) * 1e-3

    def feedback(self) -> FloatArray:
        """The drives' encoders, as LinuxCNC reads them (6,), m."""
        return self.pins("joint.{}.motor-pos-fb")

    def offset_counts(self) -> np.ndarray:
        """The external-offset counts motion follows now (6,), int: the stream guard's output."""
        return np.array([int(self.hal.get_value(f"axis.{c.lower()}.eoffset-counts")) for c in COORDINATES],
                        dtype=np.int64)

    def fifo_depth(self) -> int:
        depth: int = self.stream.depth
        return depth

    def servo_periods(self) -> tuple[float, float, float]:
        """LinuxCNC's own measure of its servo thread since it started (timedelta): the shortest and the longest
        period and the jitter (the longest departure from the nominal period), s."""
        return tuple(float(self.hal.get_value(f"timedelta.0.{k}")) * 1e-9 for k in ("min", "max", "jitter"))  # type: ignore[return-value]

    def underruns(self) -> int:
        """The servo periods the streamer found its FIFO empty since LinuxCNC started (its pin
        streamer.0.underruns: LinuxCNC 2.9 never reads an empty FIFO, so the FIFO's own counter stays 0)."""
        return int(self.hal.get_value("streamer.0.underruns"))

    # ---------------------------------------------------------------- the stream guard (stream_guard_hal)
    def stall_latched(self) -> bool:
        """The stream guard holds the legs (its latch is set: the FIFO ran dry, or the driver tripped it)."""
        return bool(self.hal.get_value(STALL_STATE_PIN))

    def trip(self) -> None:
        """Stop every leg in LinuxCNC's servo thread from the next period on (at the guard's deceleration), and
        hold them there whatever the stream does next, until rearm(): the stop that needs no NML command."""
        self.hal.set_p(STALL_TRIP_PIN, "1")

    def rearm_begin(self) -> None:
        """Open the guard's latch (first half: its reset held; rearm_end() a few servo periods later): the legs
        follow the stream again. Only with the stream flowing (samples in the FIFO) at the guard's output
        position, with the legs at rest."""
        self.hal.set_p(STALL_TRIP_PIN, "0")
        self.hal.set_p(STALL_REARM_PIN, "1")

    def rearm_end(self) -> None:
        self.hal.set_p(STALL_REARM_PIN, "0")

    def guard_output(self) -> FloatArray:
        """The stream guard's output (6,) m relative to the offsets' zero: what motion follows now."""
        return np.array([float(self.hal.get_value(f"hxs{i}-lim.out")) for i in range(6)]) * EOFFSET_SCALE_MM * 1e-3

    # ---------------------------------------------------------------- the stream
    def write(self, counts: np.ndarray, first_index: int) -> int:
        """Write samples (n, 6) counts with indices first_index...; returns how many went in (the FIFO may be full)."""
        n = 0
        for row in counts:
            if not self.stream.writable:
                break
            self.stream.write((*(float(v) for v in row), int(first_index + n) & 0x7FFFFFFF))
            n += 1
        self.written += n
        return n

    def rows_waiting(self) -> bool:
        """The sampler has recorded a row not read yet (the servo thread ran since the last read_samples)."""
        return bool(self.samples.readable)

    def read_samples(self) -> np.ndarray:
        """The sampler's rows since the last read (n, 13): six drive commands (mm), six encoders (mm) and the
        index of the sample the streamer emitted in that period."""
        rows = []
        while self.samples.readable:
            rows.append(self.samples.read())
        return np.array(rows, dtype=np.float64).reshape(-1, 13)

    # ---------------------------------------------------------------- the machine
    def poll_error(self) -> str:
        msg = self.errors.poll()
        return str(msg[1]) if msg else ""

    def task_state(self) -> int:
        self.stat.poll()
        return int(self.stat.task_state)

    def position(self) -> FloatArray:
        """LinuxCNC's commanded position of the six coordinates (6,), m."""
        self.stat.poll()
        return np.array([self.stat.position[i] for i in POSITION_INDEX]) * 1e-3

    def _wait(self, done: Any, what: str) -> None:
        end = time.monotonic() + self.timeout
        while True:
            self.stat.poll()
            if done():
                return
            err = self.poll_error()
            if err:
                raise LinuxCncError(f"LinuxCNC: {err} ({what})")
            if time.monotonic() > end:
                raise LinuxCncError(f"LinuxCNC: {what} not done in {self.timeout:.0f} s")
            time.sleep(0.005)

    def machine_on(self) -> None:
        """E-stop reset, machine on, every joint homed (absolute encoders: no motion), MDI mode (coordinated:
        the external offsets apply)."""
        lc = self.lcnc
        self.stat.poll()
        if self.stat.task_state != lc.STATE_ON:
            self.command.state(lc.STATE_ESTOP_RESET)
            self.command.wait_complete()
            self.command.state(lc.STATE_ON)
            self.command.wait_complete()
            self._wait(lambda: self.stat.task_state == lc.STATE_ON, "switching on")
        if not all(self.stat.homed[:6]):
            self.command.mode(lc.MODE_MANUAL)
            self.command.wait_complete()
            self.command.home(-1)
            self.command.wait_complete()
            self._wait(lambda: all(self.stat.homed[:6]), "homing")
        if self.stat.task_mode != lc.MODE_MDI:
            self.command.mode(lc.MODE_MDI)
            self.command.wait_complete()
            self._wait(lambda: self.stat.task_mode == lc.MODE_MDI, "MDI mode")

    def machine_off(self) -> None:
        self.command.state(self.lcnc.STATE_OFF)
        self.command.wait_complete()

    def estop(self) -> None:
        self.command.state(self.lcnc.STATE_ESTOP)
        self.command.wait_complete()

    def eoffsets(self) -> FloatArray:
        """The external offsets in force (6,), m."""
        return np.array([float(self.hal.get_value(f"axis.{c.lower()}.eoffset")) for c in COORDINATES]) * 1e-3

    def eoffset_limited(self) -> bool:
        return bool(self.hal.get_value("motion.eoffset-limited"))
