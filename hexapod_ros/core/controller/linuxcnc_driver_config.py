"""The LinuxCNC 2.9 configuration that makes LinuxCNC the cell's joint driver (`joint_driver_linuxcnc`).

How the guard-checked leg trajectory enters LinuxCNC, and why this way:
  * identity kinematics (trivkins, coordinates X Y Z U V W, all linear): joint N and axis N are the drive
    length of leg N+1 in controller units (mm), the lengths the guard checked and the driver's queue holds;
  * the driver writes one sample of the six drive lengths per servo period, ahead of time, into the realtime
    `streamer` FIFO; the streamer hands one sample to motion in every servo period, as external offsets
    (axis.L.eoffset-counts, 1 nm a count). Motion's external-offset planner chases each sample with the
    offsets' acceleration share (OFFSET_AV_RATIO x MAX_ACCELERATION), set far beyond the machine's (90 m/s^2):
    it commands a sample STREAM_DELAY_PERIODS periods after the streamer emitted it (the thread's order), lags a
    ramp by v^2 / 2a at velocity v (56 um, 0.56 ms at 0.1 m/s), and comes to rest within a dt^2 / 1000
    (0.09 um) of it. The driver writes every sample that many periods early and ahead by v|v| / 2a (follower_lead), so
    each sample is commanded at its own time; a larger allocation would shrink the lag but widen the dead
    band at rest (9 um at 9000 m/s^2);
  * LinuxCNC keeps what a controller keeps: the drives' enable (machine on, the E-stop chain), the soft
    limits (the stroke: an offset that would pass one is held there and reported), the following error of
    every joint against its drive's encoder, the hardware limit switches and amplifier faults. Each trips
    LinuxCNC's own error, which the driver turns into a FAULT naming it;
  * a stream guard in HAL between the streamer and the offsets (stream_guard_hal): while the stream flows,
    each sample passes unchanged (limit3 loaded: out = in); when the FIFO runs dry (the bridge stalled longer
    than its lead) or the driver trips it, a latch switches every leg to a controlled stop in the realtime
    thread: from its velocity to rest at `stall_deceleration` (the planner's leg acceleration), on the spot it
    can stop at, never back. The latch holds the legs there, whatever the stream does next, until the driver
    re-arms it (an enable at rest). The bridge cannot act while it is stalled; the servo thread can;
  * a `sampler`, last in the thread, records every servo period's drive commands (joint.N.motor-pos-cmd),
    the encoders after the drives ran, and the index of the sample the streamer emitted: the driver's
    tracking error (sample minus encoder, same period) and the positions the machine was driven to (what
    the simulated machine behind the drives moves by).
Why not the alternatives: G93 inverse-time segments through LinuxCNC's planner drift from the samples'
times (about 30 ms in 2 s here: each segment ends on a servo period, blends shorten corners); jog-counts or
external offsets under a realistic acceleration lag by v^2 / 2a (11 mm at the campaign's speeds); streaming
straight into the drives would bypass motion's limits and following-error supervision.

Machine units mm and s; SI everywhere else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hexapod_ros.core.controller.linuxcnc_config import HEADLESS_DISPLAY, SERVO_PERIOD, LinuxCncConfig
from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.core.model.geometry import LEG_NAMES, HexapodGeometry

#: servo periods from the streamer's output to motion's joint.N.motor-pos-cmd (measured in LinuxCNC 2.9:
#: the streamer runs after motion in the thread, motion reads it the next period, and its external-offset
#: planner and the joint command follow; test_node_driver... checks it. The driver writes this much early)
STREAM_DELAY_PERIODS = 4
#: one count of axis.L.eoffset-counts, mm (1 nm; an s32 then reaches +-2.1 m)
EOFFSET_SCALE_MM = 1e-6
#: the axes' acceleration, mm/s^2, of which the external offsets get OFFSET_AV_RATIO: a follower, not a limit
#: (see the module text)
FOLLOWER_ACCELERATION_MM = 1.0e5
#: OFFSET_AV_RATIO: the share of each axis's velocity and acceleration given to the external offsets
OFFSET_AV_RATIO = 0.9
#: the coordinate letters of identity kinematics, joint N = letter N (all linear)
COORDINATES = "XYZUVW"
#: the streamer's pins: six drive lengths (external-offset counts, as floats: whole counts while streaming) and
#: the sample's index
STREAM_CFG = "ffffffs"
#: the stream guard's HAL names (stream_guard_hal): the latch, the pin the driver trips it with, the pin that
#: re-arms it, and per leg the limiter whose output the offsets follow
STALL_LATCH = "hxs-stall"
STALL_TRIP_PIN = "hxs-trip.in1"
STALL_REARM_PIN = "hxs-stall.reset"
STALL_STATE_PIN = "hxs-stall.out"
GUARD_OUTPUT = "hxs{}-lim.out"  # float counts, leg index 0..5
#: the margin (servo periods of travel) the stop point of a dry stream is placed beyond the shortest stop: the
#: point is latched a period before the limiter starts the stop, and limit3 needs a period to land on a point
#: (measured on limit3's algorithm: with 3 periods and the speed held to its latched value the stop never speeds
#: up, never reverses by more than 0.05 um, and never decelerates harder than the limit, from 0.01 to 500 mm/s)
STALL_MARGIN_PERIODS = 3.0
#: the share of stall_deceleration the guard's limiter runs at: limit3 lands on its stop point with a ripple of a
#: few per cent above its own limit (measured: 0.527 m/s^2 at 0.5), so that the stop stays within the cell's
STALL_SHARE = 0.9
#: the sampler's pins: six drive commands (mm), the six encoders after the drives ran (mm), and the index of
#: the sample the streamer emitted in the same period (the commands of period k come from the sample emitted
#: STREAM_DELAY_PERIODS before)
SAMPLE_CFG = "ffffffffffffs"
#: the observer's sampler (sampler.1): the six drive commands (mm) every period and the period's number (a clock
#: counting servo periods: rows a full FIFO dropped show as a gap), for whoever reads it
OBSERVER_CFG = "fffffff"
OBSERVER_DEPTH = 16384


@dataclass(frozen=True)
class DriverLimits:
    """The drives' limits LinuxCNC enforces, SI: leg velocity (m/s; the external offsets' share), joint
    velocity and acceleration for LinuxCNC's own joint jogging (m/s, m/s^2), the following error (m),
    the limit switches' distance beyond the stroke (m), the deceleration of the stream guard's stop (m/s^2)."""

    leg_velocity: float = 0.5
    jog_velocity: float = 0.05
    jog_acceleration: float = 0.5
    following_error: float = 0.001
    limit_switch_margin: float = 0.002
    encoder_resolution: float = 0.5e-6  # m, the simulated drives' absolute encoders (as joint_driver_sim's)
    stream_depth: int = 4096  # samples the streamer FIFO holds (4 s at 1 kHz)
    #: m/s^2: the realtime stop of a stream that ran dry (the bridge stalled past its lead) or that the driver
    #: tripped: the cell's leg acceleration (the planner's leg_acceleration), so that no stop is harsher
    stall_deceleration: float = 0.5

    def __post_init__(self) -> None:
        for name in ("leg_velocity", "jog_velocity", "jog_acceleration", "following_error", "limit_switch_margin",
                     "encoder_resolution", "stall_deceleration"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ConfigurationError(f"driver limit {name} must be a positive number, got {v!r}")
        if not (isinstance(self.stream_depth, int) and 256 <= self.stream_depth <= 65536):
            raise ConfigurationError(f"stream_depth must be an integer in [256, 65536] samples, got {self.stream_depth!r}")


def follower_lead(v: np.ndarray) -> np.ndarray:
    """How far ahead (m) of a sample moving at v (m/s) the stream must be for motion's external-offset
    planner, which lags a ramp by v^2 / 2a, to command the sample itself: v|v| / 2a."""
    a = FOLLOWER_ACCELERATION_MM * OFFSET_AV_RATIO * 1e-3
    vel = np.asarray(v, dtype=np.float64)
    out: np.ndarray = vel * np.abs(vel) / (2.0 * a)
    return out


def stream_guard_hal(stall_deceleration: float, servo_period: float = SERVO_PERIOD) -> list[str]:
    """HAL lines of the stream guard between streamer.0 and the external offsets (after `addf streamer.0`).

    Per leg i: hxs<i>-pick chooses the limiter's input (the stream's sample, or the latched stop point), and
    hxs<i>-lim (limit3) follows it: loaded (out = in, exactly) while the latch is open, limited to
    STALL_SHARE x `stall_deceleration` (m/s^2) while it is set. hxs<i>-vel (ddt), -speed (abs), -speedp, -vv (mult2) and
    -stop-at (scale) compute, every period, where the leg would come to rest from its velocity v at that
    deceleration: out + v|v| / 2a + STALL_MARGIN_PERIODS T v; hxs<i>-latch holds that point from the moment the
    latch is set, and hxs<i>-vlatch the speed then (-vcap: |v| + 1 count/s), the limiter's speed limit: the stop
    never speeds the leg up. mux-gen.0<i> turns the limiter's output (float counts) into the offsets' s32 counts.
    The latch hxs-stall is set by an empty FIFO or by the driver (hxs-trip.in1), and only the driver clears it
    (hxs-stall.reset, with the stream flowing again at the legs' position). The realtime thread acts in the
    next period whatever the bridge does."""
    a = STALL_SHARE * stall_deceleration * 1e3 / EOFFSET_SCALE_MM  # counts/s^2
    legs = range(6)
    out = [
        "# the stream guard (core.controller.linuxcnc_driver_config.stream_guard_hal): each sample passes to the",
        "# offsets unchanged while the stream flows; a dry FIFO (the bridge stalled past its lead) or the driver",
        f"# sets the latch hxs-stall, and every leg then stops from its velocity within {stall_deceleration:g} m/s^2 in this",
        "# thread and holds until the driver re-arms the latch (an enable at rest). Counts: "
        f"{EOFFSET_SCALE_MM:g} mm. These modules",
        "# are loaded here with these names: a machine HAL that needs more instances adds names to these lines.",
        "loadrt or2 names=hxs-trip",
        "loadrt flipflop names=hxs-stall",
        "loadrt ddt names=" + ",".join(f"hxs{i}-vel" for i in legs),
        "loadrt abs names=" + ",".join(f"hxs{i}-speed" for i in legs),
        "loadrt scale names=" + ",".join(f"hxs{i}-speedp,hxs{i}-stop-at,hxs{i}-vcap" for i in legs),
        "loadrt mult2 names=" + ",".join(f"hxs{i}-vv" for i in legs),
        "loadrt mux2 names=" + ",".join(f"hxs{i}-latch,hxs{i}-vlatch,hxs{i}-pick" for i in legs),
        "loadrt limit3 names=" + ",".join(f"hxs{i}-lim" for i in legs),
        "loadrt mux_generic config=" + ",".join("fs2" for _ in legs),
        "addf hxs-trip servo-thread", "addf hxs-stall servo-thread",
        "net stream-empty streamer.0.empty => hxs-trip.in0",
        "net stream-stall-set hxs-trip.out => hxs-stall.set",
        "net stream-stall hxs-stall.out",
        "net stream-flowing hxs-stall.out-not",
    ]
    for i in legs:
        out += [
            f"# {LEG_NAMES[i]}",
            *(f"addf hxs{i}-{f} servo-thread" for f in ("vel", "speed", "speedp", "vv", "stop-at", "latch", "vcap",
                                                          "vlatch", "pick", "lim")),
            f"addf mux-gen.{i:02d} servo-thread",
            f"net stream-{LEG_NAMES[i]} streamer.0.pin.{i} => hxs{i}-pick.in0",
            f"net guard-{LEG_NAMES[i]} hxs{i}-lim.out => hxs{i}-vel.in hxs{i}-stop-at.offset mux-gen.{i:02d}.in-float-00",
            f"net guard-{LEG_NAMES[i]}-v hxs{i}-vel.out => hxs{i}-speed.in hxs{i}-vv.in0",
            f"net guard-{LEG_NAMES[i]}-speed hxs{i}-speed.out => hxs{i}-speedp.in hxs{i}-vcap.in",
            f"setp hxs{i}-vcap.gain 1.0", f"setp hxs{i}-vcap.offset 1.0",
            f"net guard-{LEG_NAMES[i]}-vcap hxs{i}-vcap.out => hxs{i}-vlatch.in0",
            f"net guard-{LEG_NAMES[i]}-vmax hxs{i}-vlatch.out => hxs{i}-vlatch.in1 hxs{i}-lim.maxv",
            f"setp hxs{i}-speedp.gain 1.0", f"setp hxs{i}-speedp.offset {2.0 * a * STALL_MARGIN_PERIODS * servo_period:.9g}",
            f"net guard-{LEG_NAMES[i]}-speedp hxs{i}-speedp.out => hxs{i}-vv.in1",
            f"net guard-{LEG_NAMES[i]}-vv hxs{i}-vv.out => hxs{i}-stop-at.in",
            f"setp hxs{i}-stop-at.gain {1.0 / (2.0 * a):.9g}",
            f"net guard-{LEG_NAMES[i]}-stop-at hxs{i}-stop-at.out => hxs{i}-latch.in0",
            f"net guard-{LEG_NAMES[i]}-latched hxs{i}-latch.out => hxs{i}-latch.in1 hxs{i}-pick.in1",
            f"net stream-stall => hxs{i}-latch.sel hxs{i}-vlatch.sel hxs{i}-pick.sel",
            f"net guard-{LEG_NAMES[i]}-target hxs{i}-pick.out => hxs{i}-lim.in",
            f"net stream-flowing => hxs{i}-lim.load",
            f"setp hxs{i}-lim.maxa {a:.9g}",
        ]
    return out


def drive_home(geometry: HexapodGeometry) -> np.ndarray:
    """Where the simulated drives power up: mid-stroke (6,), m (the simulated driver's home too)."""
    return np.asarray(geometry.stroke_mid, dtype=np.float64)


def linuxcnc_driver_config(geometry: HexapodGeometry, limits: DriverLimits | None = None, display: str = "",
                           start_lengths: np.ndarray | None = None) -> LinuxCncConfig:
    """INI and HAL files of LinuxCNC as the cell's joint driver over `geometry`'s stroke (controller units),
    with simulated drives (absolute encoders) starting at `start_lengths` (6,) m (None: mid-stroke). On the
    machine, drives_sim.hal is replaced by the real drives' HAL (drives_machine.hal says what to wire)."""
    lim = limits or DriverLimits()
    if display and not all(c.isalnum() or c in "_-." for c in display):
        raise ConfigurationError(f"display must be a LinuxCNC display program's name, got {display!r}")
    start = drive_home(geometry) if start_lengths is None else np.asarray(start_lengths, dtype=np.float64)
    if start.shape != (6,) or np.any(start < geometry.stroke_min) or np.any(start > geometry.stroke_max):
        raise ConfigurationError(f"start_lengths must be 6 lengths within the stroke (m), got {np.asarray(start).tolist()}")
    lo, hi = geometry.stroke_min * 1e3, geometry.stroke_max * 1e3
    leg_v = lim.leg_velocity * 1e3 / OFFSET_AV_RATIO
    ini = [
        "# LinuxCNC as hexapod_ros's joint driver (joint_driver_linuxcnc), written by `hexapod controller-config",
        f"# linuxcnc-driver` for the stroke of {geometry.name}.",
        "# UNITS: mm, mm/s, mm/s^2; SERVO_PERIOD in ns. Joint N = axis N (X Y Z U V W) = leg N+1's drive length",
        "# in controller units. The motion comes from hexapod_ros's workspace guard through the driver's sample",
        "# stream (external offsets); the acceleration below is the stream follower's, not a limit: hexapod_ros",
        "# checks the trajectory. Do not run G-code in this configuration: its planner has the same allocation.",
        "",
        "[EMC]", "VERSION = 1.1", f"MACHINE = hexapod_ros driver {geometry.name[:60]}", "DEBUG = 0",
        "",
        "[DISPLAY]", f"DISPLAY = {display or './hexapod_headless_display'}", "CYCLE_TIME = 0.100",
        "POSITION_OFFSET = RELATIVE", "POSITION_FEEDBACK = ACTUAL", "MAX_FEED_OVERRIDE = 1.0",
        "",
        "[RS274NGC]", "PARAMETER_FILE = hexapod.var", "RS274NGC_STARTUP_CODE = G21 G90 G40 G49 G94 G17",
        "",
        "[EMCMOT]", "EMCMOT = motmod", "COMM_TIMEOUT = 1.0", f"SERVO_PERIOD = {round(SERVO_PERIOD * 1e9)}",
        "",
        "[TASK]", "TASK = milltask", "CYCLE_TIME = 0.001",
        "",
        "[HAL]", "HALFILE = core.hal", "HALFILE = stream.hal",
        "# the drives: simulated for rehearsal; on the machine, the real drives' HAL (see drives_machine.hal)",
        "HALFILE = drives_sim.hal", "HALFILE = record.hal",
        "",
        "[TRAJ]", "COORDINATES = X Y Z U V W", "LINEAR_UNITS = mm", "ANGULAR_UNITS = degree",
        f"MAX_LINEAR_VELOCITY = {leg_v:.6f}", f"DEFAULT_LINEAR_VELOCITY = {lim.jog_velocity * 1e3:.6f}",
        "",
        "[EMCIO]", "EMCIO = io", "CYCLE_TIME = 0.100", "TOOL_TABLE = tool.tbl",
        "",
        "[KINS]", "KINEMATICS = trivkins coordinates=XYZUVW", "JOINTS = 6",
    ]
    for i in range(6):
        ini += [
            "", f"[JOINT_{i}]", f"# {LEG_NAMES[i]}: drive length (mm)", "TYPE = LINEAR",
            f"MIN_LIMIT = {lo[i]:.6f}", f"MAX_LIMIT = {hi[i]:.6f}",
            f"MAX_VELOCITY = {lim.jog_velocity * 1e3:.6f}", f"MAX_ACCELERATION = {lim.jog_acceleration * 1e3:.6f}",
            f"FERROR = {lim.following_error * 1e3:.6f}", f"MIN_FERROR = {lim.following_error * 1e3:.6f}",
            "HOME_SEARCH_VEL = 0", "HOME_LATCH_VEL = 0", "HOME_ABSOLUTE_ENCODER = 2", "HOME_OFFSET = 0",
            f"HOME = {start[i] * 1e3:.6f}", "HOME_SEQUENCE = 0",
            "", f"[AXIS_{COORDINATES[i]}]", f"MIN_LIMIT = {lo[i]:.6f}", f"MAX_LIMIT = {hi[i]:.6f}",
            f"MAX_VELOCITY = {leg_v:.6f}", f"MAX_ACCELERATION = {FOLLOWER_ACCELERATION_MM:.1f}",
            f"OFFSET_AV_RATIO = {OFFSET_AV_RATIO}",
        ]
    core = [
        "# hexapod_ros driver: identity kinematics, motion, the servo thread (1 ms), I/O and the E-stop chain.",
        "loadrt [KINS]KINEMATICS",
        "loadrt [EMCMOT]EMCMOT servo_period_nsec=[EMCMOT]SERVO_PERIOD num_joints=[KINS]JOINTS",
        "addf motion-command-handler servo-thread",
        "addf motion-controller servo-thread",
        "# E-stop: the simulated machine loops it; on the machine, wire the real E-stop chain here",
        "net estop-loop iocontrol.0.user-enable-out => iocontrol.0.emc-enable-in",
        "net tool-prep-loop iocontrol.0.tool-prepare => iocontrol.0.tool-prepared",
        "net tool-change-loop iocontrol.0.tool-change => iocontrol.0.tool-changed",
    ]
    stream = [
        "# hexapod_ros driver: the sample stream. streamer.0 (written by joint_driver_linuxcnc) emits one sample",
        "# per servo period: pins 0-5 the six drive lengths as external-offset counts "
        f"({EOFFSET_SCALE_MM:g} mm each), pin 6 the sample's index.",
        "# sampler.0 records per period the drive commands (mm) and the index of the sample they came from.",
        f"loadrt streamer depth={lim.stream_depth} cfg={STREAM_CFG}",
        f"loadrt sampler depth={lim.stream_depth},{OBSERVER_DEPTH} cfg={SAMPLE_CFG},{OBSERVER_CFG}",
        "addf streamer.0 servo-thread",
    ]
    stream += stream_guard_hal(lim.stall_deceleration)
    for i in range(6):
        letter = COORDINATES[i].lower()
        stream += [f"net stream-{LEG_NAMES[i]}-counts mux-gen.{i:02d}.out-s32 => axis.{letter}.eoffset-counts",
                   f"setp axis.{letter}.eoffset-scale {EOFFSET_SCALE_MM:g}",
                   f"setp axis.{letter}.eoffset-enable 1"]
    stream += ["setp streamer.0.enable 1"]
    stream += [f"net j{i}-motor-cmd joint.{i}.motor-pos-cmd => sampler.0.pin.{i}" for i in range(6)]
    stream += [f"net j{i}-motor-fb => sampler.0.pin.{i + 6}" for i in range(6)]
    stream += ["net stream-index streamer.0.pin.6 => sampler.0.pin.12"]
    stream += ["# sampler.1: the drive commands again, for an observer outside the driver (halsampler -c 1, tests, benchmarks:",
               "# what the drives were told, period by period), and the number of the servo period (hxs-clock counts",
               "# them); full, it drops rows, which shows as a gap in that number"]
    stream += [f"net j{i}-motor-cmd => sampler.1.pin.{i}" for i in range(6)]
    stream += ["loadrt integ names=hxs-clock", f"setp hxs-clock.in {1.0 / SERVO_PERIOD:g}",
               "net servo-period-count hxs-clock.out => sampler.1.pin.6"]
    record = ["# hexapod_ros driver: the sampler runs last in the servo thread, after the drives: each row is one",
              "# period's commands, the encoders they gave, and the index of the sample the streamer emitted.",
              "addf sampler.0 servo-thread",
              "addf hxs-clock servo-thread",
              "addf sampler.1 servo-thread",
              "# timedelta, first in the thread: LinuxCNC's own measure of its servo periods (min, max, jitter, ns)",
              "loadrt timedelta", "addf timedelta.0 servo-thread 1"]
    sim = [
        "# hexapod_ros driver: simulated drives for rehearsal. Each is an absolute length encoder that powers up at",
        "# its start length, follows joint.N.motor-pos-cmd while the amplifier is enabled and holds while not;",
        "# drvN-fb.in1 is a fault-injection input (mm added to the length: 0 in operation). The encoder reads the",
        f"# length rounded to its resolution ({lim.encoder_resolution * 1e6:g} um): drvN-q scales and rounds, drvN-qi / qf",
        "# convert to an integer count and back, drvN-enc scales back to mm.",
        "# Limit switches: a window comparator on each encoder, the stroke plus the switch margin.",
        "loadrt sum2 names=" + ",".join(f"drv{i}-cmd,drv{i}-fb,drv{i}-q,drv{i}-enc" for i in range(6)),
        "loadrt lowpass names=" + ",".join(f"drv{i}-hold" for i in range(6)),
        "loadrt conv_float_s32 names=" + ",".join(f"drv{i}-qi" for i in range(6)),
        "loadrt conv_s32_float names=" + ",".join(f"drv{i}-qf" for i in range(6)),
        "loadrt wcomp names=" + ",".join(f"drv{i}-limits" for i in range(6)),
    ]
    res_mm = lim.encoder_resolution * 1e3
    margin = lim.limit_switch_margin * 1e3
    for i in range(6):
        home = f"{start[i] * 1e3:.9f}"
        sim += [
            f"# {LEG_NAMES[i]}: starts at {home} mm",
            f"addf drv{i}-cmd servo-thread", f"addf drv{i}-hold servo-thread", f"addf drv{i}-fb servo-thread",
            f"addf drv{i}-q servo-thread", f"addf drv{i}-qi servo-thread", f"addf drv{i}-qf servo-thread",
            f"addf drv{i}-enc servo-thread", f"addf drv{i}-limits servo-thread",
            f"setp drv{i}-cmd.gain0 1.0", f"setp drv{i}-cmd.gain1 0.0", f"setp drv{i}-cmd.offset -{home}",
            f"setp drv{i}-fb.gain0 1.0", f"setp drv{i}-fb.gain1 1.0", f"setp drv{i}-fb.offset {home}",
            f"setp drv{i}-hold.gain 0.0",
            f"setp drv{i}-q.gain0 {1.0 / res_mm:.9g}", f"setp drv{i}-q.gain1 0.0", f"setp drv{i}-q.offset 0.5",
            f"setp drv{i}-enc.gain0 {res_mm:.9g}", f"setp drv{i}-enc.gain1 0.0", f"setp drv{i}-enc.offset 0.0",
            f"setp drv{i}-limits.min {lo[i] - margin:.6f}", f"setp drv{i}-limits.max {hi[i] + margin:.6f}",
            f"net j{i}-enable joint.{i}.amp-enable-out => drv{i}-hold.load",
            f"net j{i}-motor-cmd => drv{i}-cmd.in0",
            f"net j{i}-delta-cmd drv{i}-cmd.out => drv{i}-hold.in",
            f"net j{i}-delta drv{i}-hold.out => drv{i}-fb.in0",
            f"net j{i}-length drv{i}-fb.out => drv{i}-q.in0",
            f"net j{i}-counts-f drv{i}-q.out => drv{i}-qi.in",
            f"net j{i}-counts drv{i}-qi.out => drv{i}-qf.in",
            f"net j{i}-counts-back drv{i}-qf.out => drv{i}-enc.in0",
            f"net j{i}-motor-fb drv{i}-enc.out => joint.{i}.motor-pos-fb drv{i}-limits.in",
            f"net j{i}-pos-limit drv{i}-limits.over => joint.{i}.pos-lim-sw-in",
            f"net j{i}-neg-limit drv{i}-limits.under => joint.{i}.neg-lim-sw-in",
        ]
    machine = [
        "# hexapod_ros driver: the place for the machine's drives (replaces drives_sim.hal in the INI's [HAL]).",
        "# Per joint N (leg N+1): joint.N.motor-pos-cmd is the drive length to command (mm, controller units),",
        "# joint.N.motor-pos-fb the drive's absolute length encoder (mm), joint.N.amp-enable-out enables the",
        "# amplifier, joint.N.amp-fault-in its fault, joint.N.pos-lim-sw-in / neg-lim-sw-in the limit switches.",
        "# stream.hal nets joint.N.motor-pos-cmd as signal j<N>-motor-cmd (connect the drive to it) and records",
        "# signal j<N>-motor-fb: net the encoder as j<N>-motor-fb => joint.N.motor-pos-fb.",
        "# Wire the real E-stop chain in core.hal.",
    ]
    files = {
        "hexapod.ini": "\n".join(ini) + "\n",
        "core.hal": "\n".join(core) + "\n",
        "stream.hal": "\n".join(stream) + "\n",
        "drives_sim.hal": "\n".join(sim) + "\n",
        "drives_machine.hal": "\n".join(machine) + "\n",
        "record.hal": "\n".join(record) + "\n",
        "tool.tbl": "T1 P1 ;no tool\n",
        "hexapod.var": "",
    }
    executable: frozenset[str] = frozenset()
    if not display:
        files["hexapod_headless_display"] = HEADLESS_DISPLAY
        executable = frozenset({"hexapod_headless_display"})
    return LinuxCncConfig(files, executable, "hexapod.ini")
