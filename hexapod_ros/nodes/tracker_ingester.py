"""tracker_ingester: laser-tracker measurements in, named and registered points out (a lifecycle node).

Sources behind one interface (parameter `source`); `/tracker/measure` asks any of them for named targets and
waits until each has arrived, failed or timed out (core.metrology.request; docs/tracker.md):
  simulated  a tracker at `station_pose` measuring the true target positions from
             /hexapod/sim/ground_truth, with the range + two-angle noise of core.metrology.tracker and lost
             beams
  t2sa       SpatialAnalyzer's T2SA interface at `t2sa_address` (hexapod_ros.tracker.t2sa_client): a target
             `leg_1_ball` is SA's point `<t2sa_collection>;<t2sa_group>;leg_1_ball` unless `target_map` names another
  stream     a TCP server on 127.0.0.1:`stream_port` taking point records, one per line; a connected adapter that
             said `ADAPTER` is sent `MEASURE <id> <repeats> <targets>` and answers `@<id> <record>` or
             `@<id> ERR <target> <why>` (core.metrology.stream_protocol)
  operator   the paper's manual procedure: the request is published on /tracker/operator_prompt (the targets,
             where each should be in the tracker frame); the operator measures with the tracker's software and
             imports the export (/tracker/import_file, or paste through /tracker/operator_action, which also
             skips a target, measures one again or aborts the request)
  file       `/tracker/import_file` reads a point list or SA export (format in docs/tracker.md) and publishes it
The cell's targets are its `target_layout_file` (config/targets.yaml's format; "" = the built-in layout).
Continuous mode (simulated source): `/tracker/continuous` (std_srvs/SetBool) starts and stops it. While on,
the tracker measures `continuous_targets` at `continuous_rate` (at most the ground truth's rate, one
sample per ground-truth message at or after the next sample time: 50 Hz on the simulated cell, whose
servo runs in 20 ms batches), each sample a single shot with the
same error model, stamped with the tracker's clock (the instant of the true pose plus
`clock_offset`), source "continuous". One target is a reflector followed on the move, as a tracker
does; the three platform reflectors at once stand for a six-degree-of-freedom target (a probe whose
pose the tracker measures), so that orientation is measured on the move too.
All sources publish hexapod_interfaces/msg/TrackerMeasurement on /tracker/measurements; once the
station is registered (`/tracker/register_station`, the three base nests, best-fit rigid transform
with a residual check) points also carry their base-frame coordinates and covariance. Moving the
tracker (`/tracker/set_station`) invalidates the registration until it is redone.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from hexapod_interfaces.msg import GroundTruth, TrackerMeasurement
from hexapod_interfaces.srv import ImportPoints, Measure, OperatorAction, RegisterStation, SetStation
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import SetBool

from hexapod_ros import json_out, names
from hexapod_ros.core.calibration.data import REGISTER_STATION
from hexapod_ros.core.config_file import read_bounded_text
from hexapod_ros.core.errors import HexapodError, PointFileError, RegistrationError, RequestError
from hexapod_ros.core.metrology import stream_protocol
from hexapod_ros.core.metrology.pointfile import PointFileRow, PointStream, parse_points
from hexapod_ros.core.metrology.request import MeasurementRequest, TargetOutcome
from hexapod_ros.core.metrology.target_map import TargetMap, load_target_map
from hexapod_ros.core.metrology.targets import DEFAULT_LAYOUT, TargetLayout, load_layout, target_positions
from hexapod_ros.core.metrology.tracker import TrackerErrorModel, measure, register_station
from hexapod_ros.core.model.orientation import tt_to_matrix
from hexapod_ros.core.model.rigid import Rigid
from hexapod_ros.nodes.common import (
    Lane,
    autostart,
    destroy_entities,
    lifecycle_label,
    run_node,
    service_qos,
)
from hexapod_ros.nodes.conversions import arrays_to_pose, pose_to_arrays, set_stamp, stamp_s, truth_arrays
from hexapod_ros.nodes.parameters import check_changes, declare_table, print_help_and_exit, read_base_frame_id, table_values
from hexapod_ros.nodes.tables import TRACKER_HISTORY_DEPTH, TRACKER_SOURCES, TRACKER_TABLE
from hexapod_ros.tracker.t2sa_client import LinkLost, T2saClient, parse_address

SOURCES = TRACKER_SOURCES
#: the sources that measure on request through a MeasurementRequest (the simulated one answers at once)
REQUEST_SOURCES = ("t2sa", "stream", "operator")
MAX_TARGETS = 1000  # targets one request may name
MAX_REPEATS = 10_000  # shots per target one request may ask (the pose test takes 50)
HISTORY_DEPTH = TRACKER_HISTORY_DEPTH  # points kept by the measurement publisher until acknowledged
#: bytes a point file may have: 500 000 rows of a tracker export (about 100 bytes each) fit with room to spare
IMPORT_MAX_BYTES = 64 * 2**20
NAN3 = [math.nan] * 3


class TrackerIngester(LifecycleNode):
    def __init__(self) -> None:
        super().__init__("tracker_ingester")
        unknown = declare_table(self, TRACKER_TABLE)
        if unknown:
            self.get_logger().warn(f"not parameters of tracker_ingester (ignored): {', '.join(unknown)}")
        self._base_frame = read_base_frame_id(self)
        d = TrackerErrorModel()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._continuous = False
        self._continuous_names: list[str] = []
        self._sample_period = 0.01
        self._truth_period: float | None = None
        self._next_sample = -math.inf
        self._lock = threading.Lock()
        self._model = d
        self._station_id = "S1"
        self._true_station: Rigid | None = None
        self._registered: Rigid | None = None
        self._truth: GroundTruth | None = None
        self._nest_meas: dict[str, np.ndarray] = {}
        self._rng = np.random.default_rng(1)
        self._server: socket.socket | None = None
        self._server_thread: threading.Thread | None = None
        self.stream_port = 0
        self._entities: list[Any] = []  # created by on_configure, destroyed by on_cleanup
        self._import_lane: Lane | None = None
        self._measure_lane: Lane | None = None
        self._layout: TargetLayout = DEFAULT_LAYOUT
        self._target_map = TargetMap()
        self._t2sa: T2saClient | None = None
        self._request: MeasurementRequest | None = None  # the request in progress (one at a time)
        self._request_info: dict[str, Any] = {}
        self._request_lock = threading.Lock()  # one request at a time
        self._request_ids = 0
        self._adapter: socket.socket | None = None  # the stream adapter requests go to (the latest to say ADAPTER)
        self._adapter_name = ""
        self._adapter_lost = threading.Event()  # the adapter's connection closed (set by its reader)
        self._stream_step, self._stream_drops = "", 0  # drops of the adapter's connection in the current step

    def _on_set_parameters(self, params: list[Any]) -> Any:
        """Each change checked against the table; what is read at configure is refused while configured (the live
        ones, read when used, are taken at once)."""
        from rcl_interfaces.msg import SetParametersResult

        changes = {p.name: p.value for p in params}
        why = check_changes(TRACKER_TABLE, changes)
        if not why and self._entities:
            fixed = sorted(n for n in changes if n in TRACKER_TABLE and TRACKER_TABLE[n].when == "configure")
            if fixed:
                why = (f"{', '.join(fixed)}: read when tracker_ingester is configured; deactivate and clean up, then "
                       "configure again")
        return SetParametersResult(successful=not why, reason=why)

    def _create_entities(self) -> None:
        """The measurement publisher (a lifecycle publisher: it publishes only while active), the ground
        truth subscription and the services (on_configure)."""
        # deep history: a file import publishes its points in blocks of up to import_block, each block
        # acknowledged by every reliable subscriber before the next, so none is overwritten unseen
        self._pub = self.create_lifecycle_publisher(TrackerMeasurement, names.TRACKER_MEASUREMENTS, HISTORY_DEPTH)
        self._entities = [
            self._pub,
            self.create_subscription(GroundTruth, names.GROUND_TRUTH, self._on_truth, 10),
            self.create_service(SetStation, names.TRACKER_SET_STATION, self._set_station, qos_profile=service_qos()),
            self.create_service(OperatorAction, names.TRACKER_OPERATOR_ACTION, self._operator_action,
                                qos_profile=service_qos()),
            self.create_service(SetBool, names.TRACKER_CONTINUOUS, self._set_continuous, qos_profile=service_qos()),
        ]
        # a file import has a lane (node and thread) of its own: a long one must not hold up measuring
        self._import_lane = Lane("tracker_ingester_import")
        self._import_lane.node.create_service(ImportPoints, names.TRACKER_IMPORT_FILE, self._import,
                                              qos_profile=service_qos())
        self._import_lane.start()
        # measuring has a lane of its own: a request to a real tracker (or an operator) takes seconds to minutes,
        # while imports, operator actions and the ground truth go on
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._prompt_pub = self.create_publisher(String, names.TRACKER_OPERATOR_PROMPT, latched)
        self._entities.append(self._prompt_pub)
        self._measure_lane = Lane("tracker_ingester_measure")
        self._measure_lane.node.create_service(Measure, names.TRACKER_MEASURE, self._measure, qos_profile=service_qos())
        self._measure_lane.node.create_service(RegisterStation, names.TRACKER_REGISTER_STATION, self._register,
                                               qos_profile=service_qos())
        self._measure_lane.start()
        self._publish_prompt()

    def _destroy_entities(self) -> None:
        req = self._request
        if req is not None:
            req.abort("the tracker ingester is shutting down")
        for lane in (self._import_lane, self._measure_lane):
            if lane is not None:
                lane.close()
        self._import_lane = self._measure_lane = None
        if self._t2sa is not None:
            self._t2sa.close()
        destroy_entities(self, self._entities)
        self._entities = []

    def _active(self) -> bool:
        return lifecycle_label(self) == "active"

    # ---------------------------------------------------------------- lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        g = self.get_parameter
        try:
            table_values(self, TRACKER_TABLE)  # each value within its bounds (the table's message names it)
            src = str(g("source").value)
            self._model = TrackerErrorModel(float(g("range_mpe_a").value), float(g("range_mpe_b").value),
                                            float(g("transverse_mpe_a").value), float(g("transverse_mpe_b").value),
                                            lost_beam_probability=float(g("lost_beam_probability").value))
            v = [float(x) for x in g("station_pose").value]  # 6 finite values (the table checked them)
            self._true_station = Rigid(tt_to_matrix(v[3], v[4], v[5]).reshape(3, 3), np.array(v[:3]))
            self._station_id = str(g("station_id").value)
            self._rng = np.random.default_rng(int(g("seed").value))
            self._layout = load_layout(str(g("target_layout_file").value))
            self._target_map = load_target_map(str(g("target_map").value), str(g("t2sa_collection").value),
                                               str(g("t2sa_group").value))
            self._t2sa = None
            if src == "t2sa":
                address = str(g("t2sa_address").value)
                parse_address(address)
                self._t2sa = T2saClient(address, self._target_map, float(g("t2sa_read_timeout").value),
                                        int(g("t2sa_retries").value), busy_timeout=float(g("t2sa_busy_timeout").value),
                                        log=self.get_logger().warning)
        except HexapodError as exc:
            self.get_logger().error(f"configure refused: {exc}")
            return TransitionCallbackReturn.FAILURE
        self._source = src
        self._create_entities()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        super().on_activate(state)  # the measurement publisher starts publishing
        if self._source == "stream":
            self._start_stream(int(self.get_parameter("stream_port").value))
        extra = (f", stream on 127.0.0.1:{self.stream_port}" if self._source == "stream"
                 else f", SA at {self._t2sa.address}" if self._t2sa is not None else "")
        self.get_logger().info(f"active: {self._source} tracker, station {self._station_id}{extra}")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_stream()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_stream()
        self._destroy_entities()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_stream()
        self._destroy_entities()
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        self._stop_stream()
        self._destroy_entities()
        super().destroy_node()

    # ---------------------------------------------------------------- publishing
    def _message(self, name: str, p_t: np.ndarray, cov_t: np.ndarray, valid: bool, source: str, stamp: Any,
                 note: str = "") -> TrackerMeasurement:
        m = TrackerMeasurement(name=name, station=self._station_id, source=source, valid=valid, message=note)
        m.header.stamp = stamp
        m.header.frame_id = self._base_frame
        m.point_tracker = Point(x=float(p_t[0]), y=float(p_t[1]), z=float(p_t[2]))
        m.covariance_tracker = [float(v) for v in np.asarray(cov_t).reshape(9)]
        st = self._registered
        if st is not None and valid:
            pb = st.apply(p_t[None])[0]
            m.point_base = Point(x=float(pb[0]), y=float(pb[1]), z=float(pb[2]))
            m.covariance_base = [float(v) for v in st.apply_covariance(cov_t).reshape(9)]
            m.registered = True
        else:
            m.point_base = Point(x=math.nan, y=math.nan, z=math.nan)
            m.covariance_base = [math.nan] * 9
        return m

    def _publish_records(self, records: list[PointFileRow], source: str) -> int:
        """Publish imported or streamed points: the covariances (the file's sigmas, else the tracker's
        error model) and the registered transform computed for all of them at once."""
        if not records:
            return 0
        pos = np.array([r.position for r in records])  # (N, 3) m, tracker frame
        cov = self._model.covariance(pos)  # (N, 3, 3)
        for k, rec in enumerate(records):
            if rec.sigma is not None:
                cov[k] = np.diag(rec.sigma**2)
        st = self._registered
        if st is not None:
            base = st.apply(pos).tolist()
            cov_b = np.einsum("ij,njk,lk->nil", st.rotation, cov, st.rotation).reshape(-1, 9).tolist()
        now = self.get_clock().now().to_msg()
        pos_l, cov_l = pos.tolist(), cov.reshape(-1, 9).tolist()
        nan3, nan9 = Point(x=math.nan, y=math.nan, z=math.nan), [math.nan] * 9
        for k, rec in enumerate(records):
            if rec.name.startswith("nest_"):
                with self._lock:
                    self._nest_meas[rec.name] = rec.position.copy()
            m = TrackerMeasurement(name=rec.name, station=self._station_id, source=source, valid=True)
            if rec.time is not None:
                set_stamp(m.header.stamp, rec.time)
            else:
                m.header.stamp = now
            m.header.frame_id = self._base_frame
            x, y, z = pos_l[k]
            m.point_tracker = Point(x=x, y=y, z=z)
            m.covariance_tracker = cov_l[k]
            if st is not None:
                bx, by, bz = base[k]
                m.point_base = Point(x=bx, y=by, z=bz)
                m.covariance_base = cov_b[k]
                m.registered = True
            else:
                m.point_base, m.covariance_base = nan3, nan9
            self._pub.publish(m)
        return len(records)

    # ---------------------------------------------------------------- simulated tracker
    def _on_truth(self, msg: GroundTruth) -> None:
        t = stamp_s(msg.header.stamp)
        if self._truth is not None:  # the ground truth's period, smoothed: the rate continuous mode can reach
            prev = self._truth.header.stamp
            dt = t - stamp_s(prev)
            if 0 < dt < 1.0:
                self._truth_period = dt if self._truth_period is None else 0.9 * self._truth_period + 0.1 * dt
        self._truth = msg
        if self._continuous and self._active():
            if self._next_sample == -math.inf:  # the first message after the mode is turned on
                self._next_sample = t
            if t + 1e-6 >= self._next_sample:  # a tolerance for the ground truth's own stamp jitter
                self._next_sample = max(self._next_sample + self._sample_period, t + 0.5 * self._sample_period)
                self._sample_continuous()

    def _sample_continuous(self) -> None:
        out, why = self._simulate(self._continuous_names, 1)
        if why:
            return
        offset = float(self.get_parameter("clock_offset").value)
        for m in out:
            m.source = "continuous"
            # a stamp of its own (the message shares the ground truth's Time object): the tracker's clock
            ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec + round(offset * 1e9)
            sec, nanosec = divmod(ns, 1_000_000_000)
            m.header.stamp = Time(sec=sec, nanosec=nanosec)
            self._pub.publish(m)

    def _set_continuous(self, req: SetBool.Request, resp: SetBool.Response) -> SetBool.Response:
        if req.data:
            if not self._active() or self._source != "simulated":
                resp.success = False
                resp.message = (f"continuous mode needs an active simulated tracker (source {self._source}, "
                                f"{lifecycle_label(self)})")
                return resp
            names = [str(n) for n in self.get_parameter("continuous_targets").value]
            rate = float(self.get_parameter("continuous_rate").value)
            known = set(self._layout.names())
            unknown = [n for n in names if n not in known]
            if not names or unknown or not (math.isfinite(rate) and rate > 0):
                resp.success = False
                resp.message = (f"continuous_targets {names} (unknown: {unknown}) and continuous_rate {rate} Hz must "
                                "name known targets and be > 0")
                return resp
            self._continuous_names, self._sample_period = names, 1.0 / rate
            self._next_sample = -math.inf
        self._continuous = bool(req.data)
        resp.success = True
        if req.data:
            truth = f", the ground truth comes at {1.0 / self._truth_period:.0f} Hz" if self._truth_period else ""
            resp.message = (f"continuous mode on: {', '.join(self._continuous_names)} at "
                            f"{1.0 / self._sample_period:g} Hz at most{truth}")
        else:
            resp.message = "continuous mode off"
        return resp

    def _simulate(self, names: list[str], repeats: int) -> tuple[list[TrackerMeasurement], str]:
        truth, st = self._truth, self._true_station
        if truth is None or not truth.valid or st is None:
            return [], "no ground truth from joint_driver_sim (/hexapod/sim/ground_truth): is the simulated cell running?"
        a, b, p, r = truth_arrays(truth)
        true_b, unknown = target_positions(names, self._layout, a, b, p, r)
        if unknown:
            return [], f"unknown target names {unknown} (known: {', '.join(self._layout.names())})"
        k = max(1, repeats)
        pts, _cov, lost = measure(np.repeat(true_b, k, axis=0), st, self._model, self._rng)
        pts = pts.reshape(len(names), k, 3)
        lost = lost.reshape(len(names), k)
        out = []
        stamp = truth.header.stamp
        for i, name in enumerate(names):
            if np.all(lost[i]):
                out.append(self._message(name, np.array(NAN3), np.full((3, 3), math.nan), False, "simulated", stamp,
                                         "lost beam"))
                continue
            mean = np.nanmean(pts[i], axis=0)
            n_ok = int((~lost[i]).sum())
            cov = self._model.covariance(mean[None])[0] / n_ok
            if name.startswith("nest_"):
                self._nest_meas[name] = mean
            out.append(self._message(name, mean, cov, True, "simulated", stamp,
                                     "" if n_ok == k else f"{k - n_ok} of {k} lost beam"))
        return out, ""

    # ---------------------------------------------------------------- services
    def _measure(self, req: Measure.Request, resp: Measure.Response) -> Measure.Response:
        t0 = time.monotonic()
        try:
            return self._measure_answer(req, resp)
        finally:
            resp.elapsed = time.monotonic() - t0

    def _measure_answer(self, req: Measure.Request, resp: Measure.Response) -> Measure.Response:
        if not self._active():
            resp.success, resp.message = False, f"tracker_ingester is {lifecycle_label(self)}, not active (lifecycle)"
            return resp
        names_ = [str(n) for n in req.names]
        if not names_ or len(set(names_)) != len(names_) or len(names_) > MAX_TARGETS:
            resp.success, resp.message = False, (f"names must be 1 to {MAX_TARGETS} distinct targets, got "
                                                 f"{len(names_)}: {names_[:10]}")
            return resp
        if int(req.repeats) > MAX_REPEATS:
            resp.success, resp.message = False, f"repeats must be at most {MAX_REPEATS}, got {req.repeats}"
            return resp
        if self._source == "file":
            resp.success, resp.message = False, ("the file source measures nothing on request: import the points "
                                                 "(/tracker/import_file), or use the t2sa, stream or operator source")
            return resp
        if self._source == "simulated":
            try:
                out, why = self._simulate(names_, int(req.repeats))
            except RequestError as exc:
                out, why = [], str(exc)
            if why:
                resp.success, resp.message = False, why
                return resp
            for m in out:
                self._pub.publish(m)
            resp.measurements = out
            lost = [m.name for m in out if not m.valid]
            resp.success = True
            resp.message = f"lost beam on {lost}" if lost else f"{len(out)} targets measured"
            return resp
        expected = [(q.x, q.y, q.z) for q in req.expected]
        if expected and len(expected) != len(names_):
            resp.success, resp.message = False, f"expected has {len(expected)} points for {len(names_)} names"
            return resp
        timeout = float(req.timeout)
        if not (math.isfinite(timeout) and timeout >= 0):
            resp.success, resp.message = False, f"timeout must be >= 0 s, got {timeout}"
            return resp
        info = {"step": str(req.step), "index": int(req.index), "total": int(req.total), "label": str(req.label),
                "expected_base": expected}
        ok, message, outcomes = self.request_targets(names_, int(req.repeats), timeout, info)
        resp.measurements = self._publish_outcomes(outcomes)
        resp.success, resp.message = ok, message
        return resp

    def request_targets(self, names_: list[str], repeats: int, timeout: float, info: dict[str, Any]
                        ) -> tuple[bool, str, list[TargetOutcome]]:
        """Ask the request source for `names_` and wait for every target: (answered as a whole, message, one
        outcome per target). One request at a time (a second waits for the first)."""
        g = self.get_parameter
        if timeout <= 0:
            timeout = float(g("operator_timeout" if self._source == "operator" else "measure_timeout").value)
        with self._request_lock:
            self._request_ids += 1
            request = MeasurementRequest(self._request_ids, names_, repeats if repeats > 0 else 1, timeout)
            self._request, self._request_info = request, info
            try:
                ok, why = self._dispatch(request, info)
            finally:
                self._request = None
                self._publish_prompt()
            outcomes = request.outcomes()
        got = [o.name for o in outcomes if o.ok]
        bad = [f"{o.name}: {o.error}" for o in outcomes if not o.ok]
        if ok and not request.done():
            ok, why = False, (f"timed out after {timeout:g} s: measured {got or 'nothing'}, missing "
                              f"{request.pending()}")
        if not ok:
            return False, f"{self._source}: {why}" + (f" ({'; '.join(bad)})" if bad and why not in bad[0] else ""), outcomes
        return True, (f"{len(got)} targets measured" + (f"; failed: {'; '.join(bad)}" if bad else "")), outcomes

    def _dispatch(self, request: MeasurementRequest, info: dict[str, Any]) -> tuple[bool, str]:
        """Send `request` to the source and wait; (False, why) when it could not be answered as a whole."""
        if self._source == "t2sa":
            assert self._t2sa is not None
            try:
                self._t2sa.measure(request, str(info.get("step", "")))
            except LinkLost as exc:
                request.abort(str(exc))
                self.get_logger().error(str(exc))
                return False, str(exc)
            return True, ""
        if self._source == "stream":
            return self._dispatch_stream(request, str(info.get("step", "")))
        # operator: the prompt says what to measure; imports, pastes and the operator's actions answer
        self._publish_prompt()
        self.get_logger().info(f"operator: measure {', '.join(request.names)}"
                               + (f" (pose {info['index']} of {info['total']}, {info['label']})" if info.get("index") else ""))
        while not request.wait(1.0):
            if time.monotonic() >= request.deadline or request.aborted:
                break
            self._publish_prompt()  # the elapsed time, once a second
        if request.aborted:
            return False, request.aborted
        return True, ""

    def _dispatch_stream(self, request: MeasurementRequest, step: str) -> tuple[bool, str]:
        """The request to the connected adapter; a dropped connection is waited out once per step (the adapter
        reconnects, the targets still pending are asked again), a second drop in the step fails the request."""
        if step != self._stream_step:
            self._stream_step, self._stream_drops = step, 0
        reconnect = float(self.get_parameter("adapter_reconnect_timeout").value)
        while True:
            conn = self._adapter
            if conn is None:
                end = time.monotonic() + (reconnect if self._stream_drops else 0.0)
                while self._adapter is None and time.monotonic() < min(end, request.deadline):
                    time.sleep(0.05)
                conn = self._adapter
            if conn is None:
                why = (f"no tracker adapter is connected to the stream port 127.0.0.1:{self.stream_port} (an adapter "
                       "connects and sends 'ADAPTER <name>'; docs/tracker.md)")
                if self._stream_drops:
                    why = f"the adapter did not reconnect within {reconnect:g} s after its connection dropped"
                request.abort(why)
                return False, why
            self._adapter_lost.clear()
            try:
                line = stream_protocol.request_line(request.request_id, request.repeats, request.pending())
            except RequestError as exc:
                request.abort(str(exc))
                return False, str(exc)
            try:
                conn.sendall((line + "\n").encode())
            except OSError:
                self._adapter_lost.set()
            while not request.done() and not self._adapter_lost.is_set() and time.monotonic() < request.deadline:
                request.wait(0.2)
            if not self._adapter_lost.is_set() or request.done():
                return (False, request.aborted) if request.aborted else (True, "")
            self._stream_drops += 1
            if self._stream_drops > 1:
                why = (f"the adapter's connection dropped a second time in step '{step or '-'}'; the step fails "
                       f"({request.pending()} not measured)")
                request.abort(why)
                self.get_logger().error(why)
                return False, why
            self.get_logger().warning(f"stream: the adapter's connection dropped during step '{step or '-'}'; waiting "
                                      f"{reconnect:g} s for it to reconnect, then asking again for {request.pending()}")

    def _publish_outcomes(self, outcomes: list[TargetOutcome]) -> list[TrackerMeasurement]:
        """Each outcome as a TrackerMeasurement (published: what arrived is recorded whatever the request's end)."""
        out = []
        now = self.get_clock().now().to_msg()
        for o in outcomes:
            if o.point is None:
                m = self._message(o.name, np.array(NAN3), np.full((3, 3), math.nan), False, self._source, now, o.error)
            else:
                cov = o.covariance if o.covariance is not None else self._model.covariance(o.point[None])[0] / max(o.shots, 1)
                note = o.note + (f"; the source's time {o.stamp:.3f}" if o.stamp is not None else "")
                m = self._message(o.name, o.point, cov, True, self._source, now, note.strip("; "))
                if o.name.startswith("nest_"):
                    with self._lock:
                        self._nest_meas[o.name] = o.point.copy()
            self._pub.publish(m)
            out.append(m)
        return out

    def _prompt(self) -> dict[str, Any]:
        """What the operator is asked (the operator source), as /tracker/operator_prompt carries it."""
        req, info = self._request, self._request_info
        if req is None or self._source != "operator":
            return {"active": False, "source": self._source, "station": self._station_id}
        st = self._registered
        targets = []
        outcomes = {o.name: o for o in req.outcomes()}
        pending = set(req.pending())
        expected = info.get("expected_base") or []
        for k, name in enumerate(req.names):
            e = np.array(expected[k], dtype=float) if k < len(expected) else np.full(3, math.nan)
            where: dict[str, Any] = {}
            if np.all(np.isfinite(e)):
                where["expected_base_mm"] = [round(float(v) * 1e3, 1) for v in e]
                if st is not None:
                    where["expected_tracker_mm"] = [round(float(v) * 1e3, 1) for v in st.apply_inverse(e[None])[0]]
            o = outcomes[name]
            status = "pending" if name in pending else "measured" if o.ok else ("skipped" if o.error.startswith("skipped")
                                                                                else "failed")
            item = {"name": name, "status": status, **where}
            if o.ok and o.point is not None:
                item["measured_tracker_mm"] = [round(float(v) * 1e3, 3) for v in o.point]
            elif status != "pending":
                item["error"] = o.error
            targets.append(item)
        return {"active": True, "source": "operator", "request_id": req.request_id, "station": self._station_id,
                "registered": st is not None, "step": info.get("step", ""), "index": info.get("index", 0),
                "total": info.get("total", 0), "label": info.get("label", ""), "repeats": req.repeats,
                "elapsed_s": round(time.monotonic() - req.started, 1), "timeout_s": req.timeout, "targets": targets,
                "frame": "tracker" if st is not None else "base (the station is not registered yet)"}

    def _publish_prompt(self) -> None:
        pub = getattr(self, "_prompt_pub", None)
        if pub is not None:
            try:
                pub.publish(String(data=json_out.dumps(self._prompt())))
            except Exception:
                pass

    def _operator_action(self, req: OperatorAction.Request, resp: OperatorAction.Response) -> OperatorAction.Response:
        action, target = str(req.action), str(req.target)
        request = self._request
        if action == "paste":
            try:
                res = parse_points(str(req.text), source="pasted points", default_unit=req.default_unit or "mm",
                                   target_map=self._target_map)
            except PointFileError as exc:
                resp.success, resp.message = False, str(exc)
                return resp
            answered, published = self._take_records(res.records, "operator")
            resp.success = bool(res.records)
            resp.message = (f"{len(res.records)} points pasted: {answered} answered the request, {published} published "
                            f"as they are; {len(res.errors)} rows rejected" + (f" ({'; '.join(res.errors[:3])})"
                                                                               if res.errors else ""))
            return resp
        if request is None or self._source != "operator":
            resp.success, resp.message = False, f"no operator request is waiting (source {self._source})"
            return resp
        if action == "abort":
            left = request.abort("aborted by the operator")
            resp.success, resp.message = True, f"request aborted; {left} not measured"
        elif action in ("skip", "again"):
            if target not in request.names:
                resp.success, resp.message = False, f"target '{target}' is not in the request ({request.names})"
                return resp
            if action == "skip":
                resp.success = request.fail(target, "skipped by the operator")
                resp.message = f"{target} skipped" if resp.success else f"{target} is no longer pending"
            else:
                before = next(o for o in request.outcomes() if o.name == target)
                resp.success = request.again(target)
                resp.message = f"{target}: measure it again" if resp.success else f"{target} is still pending"
                if resp.success:  # the discarded value stays in the log: the record of what the operator set aside
                    was = (f"[{', '.join(f'{v * 1e3:.4f}' for v in before.point)}] mm (tracker frame)"
                           if before.point is not None else before.error)
                    self.get_logger().info(f"operator: {target} measured again; discarded {was}")
        else:
            resp.success, resp.message = False, f"action '{action}' unknown: skip, again, abort or paste"
            return resp
        self._publish_prompt()
        return resp

    def _take_records(self, records: list[PointFileRow], source: str) -> tuple[int, int]:
        """Records that answer the operator request's pending targets go to it (published with its answer); the rest
        are published as they are. Returns (answered, published)."""
        request = self._request if self._source == "operator" else None
        rest = []
        answered = 0
        for rec in records:
            if request is not None and rec.name in request.pending():
                cov = np.diag(rec.sigma**2) if rec.sigma is not None else None
                if request.offer(rec.name, rec.position, cov, rec.time):
                    answered += 1
                    continue
            rest.append(rec)
        if answered:
            self._publish_prompt()
        return answered, self._publish_records(rest, source) if rest else 0

    def _register(self, req: RegisterStation.Request, resp: RegisterStation.Response) -> RegisterStation.Response:
        names = [f"nest_{k + 1}" for k in range(len(self._layout.nests))]
        repeats = int(self.get_parameter("registration_repeats").value)
        if self._source == "simulated":
            self._nest_meas.clear()  # a registration uses nests measured now, from this station
            nests, why = self._simulate(names, repeats)
            for m in nests:
                self._pub.publish(m)
            if why:
                resp.success, resp.message = False, why
                return resp
            lost = [m.name for m in nests if not m.valid]
            if lost:
                resp.success, resp.message = False, f"registration: lost beam on {lost}; nothing registered"
                return resp
        elif self._source in REQUEST_SOURCES:
            if not self._active():
                resp.success, resp.message = False, f"tracker_ingester is {lifecycle_label(self)}, not active"
                return resp
            with self._lock:
                self._nest_meas.clear()
            info = {"step": REGISTER_STATION, "index": 0, "total": 0, "label": "the base nests",
                    "expected_base": self._layout.nests.tolist()}
            todo = list(names)
            for attempt in range(1 + int(self.get_parameter("registration_retries").value)):
                ok, message, outcomes = self.request_targets(todo, 1 if self._source == "operator" else repeats, 0.0,
                                                             info)
                self._publish_outcomes(outcomes)
                todo = [o.name for o in outcomes if not o.ok]
                if not ok or not todo:
                    break
                self.get_logger().warning(f"registration: {message}; measuring {todo} again ({attempt + 1})")
            if not ok or todo:
                resp.success, resp.message = False, f"registration: {message}; nothing registered"
                return resp
        missing = [n for n in names if n not in self._nest_meas]
        if missing:
            resp.success, resp.message = False, f"registration: nests {missing} not measured from station {self._station_id}"
            return resp
        tol = float(req.tolerance) if req.tolerance > 0 else float(self.get_parameter("registration_tolerance").value)
        try:
            reg = register_station(np.array([self._nest_meas[n] for n in names]), self._layout.nests, names, tol)
        except RegistrationError as exc:
            self._registered = None
            resp.success, resp.message, resp.nests = False, str(exc), names
            return resp
        self._registered = reg.station
        resp.success = True
        resp.nests, resp.residuals, resp.rms = names, reg.residuals.tolist(), reg.rms
        arrays_to_pose(reg.station.translation, reg.station.rotation, resp.station_pose)
        resp.message = (f"station {self._station_id} registered: nest residuals "
                        + ", ".join(f"{n} {r * 1e3:.4f} mm" for n, r in zip(names, reg.residuals, strict=True)))
        self.get_logger().info(resp.message)
        return resp

    def _import(self, req: ImportPoints.Request, resp: ImportPoints.Response) -> ImportPoints.Response:
        if not self._active():
            resp.success, resp.message = False, f"tracker_ingester is {lifecycle_label(self)}, not active (lifecycle)"
            return resp
        path = Path(req.path)
        try:
            # a regular file, read through the bounded reader: /dev/zero or a FIFO never end
            text = read_bounded_text(path, IMPORT_MAX_BYTES, "point file", PointFileError,
                                     "a point file is CSV or whitespace-separated text")
            res = parse_points(text, source=path.name, default_unit=req.default_unit or "mm",
                               target_map=self._target_map)
        except PointFileError as exc:
            resp.success, resp.message = False, str(exc)
            return resp
        limit = int(self.get_parameter("import_max_points").value)
        if len(res.records) > limit:
            resp.success, resp.message = False, (f"{path.name}: {len(res.records)} points, more than import_max_points "
                                                 f"{limit}: split the file")
            resp.errors = res.errors
            return resp
        if req.station:
            self._station_id = req.station
        t0 = time.monotonic()
        records = res.records
        answered = 0
        if self._request is not None and self._source == "operator":  # the operator's export answers the request
            pending = set(self._request.pending())
            mine = [r for r in records if r.name in pending]
            answered, _ = self._take_records(mine, "file")
            records = [r for r in records if r.name not in pending]
        delivered, sent, stopped = self._publish_acknowledged(records)
        delivered, sent = delivered + answered, sent + answered
        took = time.monotonic() - t0
        resp.imported, resp.sent = delivered, sent
        resp.errors = res.errors
        resp.success = not stopped
        resp.message = (f"{delivered} points imported from {path.name} ({res.unit}) and acknowledged by every reliable "
                        f"subscriber in {took:.1f} s; {len(res.errors)} rows rejected"
                        + (f"; {answered} answered the operator's request" if answered else ""))
        if stopped:
            resp.message += f"; {stopped}"
            self.get_logger().error(resp.message)
        return resp

    def _publish_acknowledged(self, records: list[PointFileRow]) -> tuple[int, int, str]:
        """Publish `records` in blocks, each acknowledged by every reliable subscriber before the next
        (a burst larger than the publisher's history would otherwise overwrite unacknowledged points).
        A slow subscriber is waited for as long as it keeps up import_min_rate: the import stops only when
        the points sent are not acknowledged import_ack_timeout + their number / import_min_rate s after the
        start. Returns
        (points acknowledged, points sent, '' or why the import stopped early)."""
        from rclpy.duration import Duration

        block = max(1, int(self.get_parameter("import_block").value))
        slack = float(self.get_parameter("import_ack_timeout").value)
        rate = float(self.get_parameter("import_min_rate").value)
        done = 0
        t0 = time.monotonic()
        for start in range(0, len(records), block):
            part = records[start:start + block]
            self._publish_records(part, "file")
            # the points sent so far are due at import_min_rate since the start (a backlog a slow subscriber
            # carries from block to block counts, as its progress does): one that keeps up is never given up
            deadline = t0 + slack + (done + len(part)) / rate
            timeout = max(deadline - time.monotonic(), 0.1)
            if not self._pub.wait_for_all_acked(Duration(seconds=timeout)):
                sent = done + len(part)
                return done, sent, (f"stopped: {sent} points sent, {done} acknowledged by every reliable "
                                    f"subscriber; points {done + 1}-{sent} were not acknowledged "
                                    f"{time.monotonic() - t0:.0f} s into the import (a subscriber slower than "
                                    f"{rate:g} points/s, stalled or gone); the rest not sent")
            done += len(part)
        return done, done, ""

    def _set_station(self, req: SetStation.Request, resp: SetStation.Response) -> SetStation.Response:
        try:
            p, r = pose_to_arrays(req.pose, "pose")
        except RequestError as exc:
            resp.success, resp.message = False, str(exc)
            return resp
        self._true_station = Rigid(r, p)
        self._station_id = req.station or f"{self._station_id}+"
        self._registered = None
        self._nest_meas.clear()
        resp.success, resp.message = True, f"tracker moved to station {self._station_id}: register it before measuring"
        return resp

    # ---------------------------------------------------------------- stream source
    def _start_stream(self, port: int) -> None:
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind(("127.0.0.1", port))
        srv.listen(2)
        srv.settimeout(0.2)
        self._server = srv
        self.stream_port = srv.getsockname()[1]
        self._server_thread = threading.Thread(target=self._serve, daemon=True)
        self._server_thread.start()

    def _stop_stream(self) -> None:
        srv, self._server = self._server, None
        if srv is not None:
            srv.close()
        if self._server_thread is not None:
            self._server_thread.join(timeout=2)
            self._server_thread = None

    def _serve(self) -> None:
        while self._server is not None:
            try:
                conn, _ = self._server.accept()
            except (TimeoutError, OSError):
                continue
            threading.Thread(target=self._client, args=(conn,), daemon=True).start()

    def _client(self, conn: socket.socket) -> None:
        """One connection of the live stream (core.metrology.pointfile.PointStream: one reply per line)."""
        stream = PointStream(default_unit="mm", max_line=int(self.get_parameter("stream_max_line").value))
        stream.line_hook = lambda line: self._adapter_line(conn, stream, line)
        with conn:
            conn.settimeout(0.5)
            while self._server is not None:
                try:
                    data = conn.recv(65536)
                except TimeoutError:
                    continue
                except OSError:
                    break
                if not data:
                    break
                self._answer(conn, stream.feed(data))
            if self._adapter is conn:
                self._adapter = None
                self._adapter_lost.set()
                self.get_logger().warning(f"stream: the adapter {self._adapter_name} disconnected")
            final = stream.close()
            if final:
                self.get_logger().info(f"stream: the last line came without a newline before the disconnect; "
                                       f"taken ({final[0][1] or 'blank'})")
                self._answer(conn, final)

    def _adapter_line(self, conn: socket.socket, stream: PointStream, line: str
                      ) -> tuple[list[PointFileRow], str] | None:
        """The two-way stream's lines (core.metrology.stream_protocol): ADAPTER, and answers tagged @<id>."""
        if line.split(None, 1)[0] == stream_protocol.HELLO:
            if self._adapter is not None and self._adapter is not conn:  # a new adapter replaces one: its requests
                self._adapter_lost.set()  # are asked again of the new one
            self._adapter, self._adapter_name = conn, ([*line.split(None, 1), "adapter"])[1].strip()
            self.get_logger().info(f"stream: adapter '{self._adapter_name}' connected: measurement on request goes to it")
            return [], "OK adapter"
        tagged = stream_protocol.parse_tagged(line)
        if tagged is None:
            return None
        req = self._request
        if req is None or req.request_id != tagged.request_id:
            return [], f"ERR request {tagged.request_id} is not waiting (late or unknown); the line is not used"
        if not tagged.record:
            ok = req.fail(tagged.error_target, f"adapter: {tagged.error}")
            return [], "OK" if ok else f"ERR target '{tagged.error_target}' is not pending in request {req.request_id}"
        try:
            res = parse_points((stream.header + "\n" if stream.header else "") + tagged.record, source="stream line",
                               default_unit=stream.unit, target_map=self._target_map)
        except PointFileError as exc:
            return [], f"ERR {exc}"
        if not res.records:
            why = "; ".join(res.errors)
            name = tagged.record.replace(",", " ").split()[0] if tagged.record.strip() else ""
            if name in req.names:
                req.fail(name, f"adapter sent a bad record: {why}")
            return [], f"ERR {why}"
        rec = res.records[0]
        cov = np.diag(rec.sigma**2) if rec.sigma is not None else None
        if not req.offer(rec.name, rec.position, cov, rec.time, req.repeats):
            return [], f"ERR target '{rec.name}' is not pending in request {req.request_id}"
        return [], "OK"

    def _answer(self, conn: socket.socket, results: list[tuple[list[Any], str]]) -> None:
        for records, reply in results:
            if records:
                self._publish_records(records, "stream")
            if reply:
                self._reply(conn, reply)

    @staticmethod
    def _reply(conn: socket.socket, text: str) -> None:
        try:
            conn.sendall((text + "\n").encode())
        except OSError:
            pass


def main(args: list[str] | None = None) -> int:
    print_help_and_exit(TRACKER_TABLE, args)
    return run_node(lambda: autostart(TrackerIngester()), "tracker_ingester", args)


if __name__ == "__main__":
    raise SystemExit(main())
