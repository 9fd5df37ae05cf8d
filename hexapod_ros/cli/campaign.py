"""`hexapod campaign`: the calibration campaign on the simulated cell, recorded to bags/<run-id>/.

Starts the cell (kinematics_server, workspace_guard, joint_driver_sim, trajectory_planner) with
tracker_ingester, calibration and recorder as separate processes, enables the drives, calls the
calibration services one by one as a cell engineer would (register_station, base_joints,
platform_joints, actuators, accuracy_check), prints each step's summary, then stops everything:
the recorder closes the bag on SIGINT. A failed step stops the campaign; the bag keeps what was
measured up to there.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

from hexapod_ros import json_out, names
from hexapod_ros.cli.cell import CELL_NODES, Cell, add_linuxcnc_wait, add_tracker_options
from hexapod_ros.cli.common import CliError
from hexapod_ros.cli.human import summary_line
from hexapod_ros.core.calibration.data import CAMPAIGN_STEPS, DESIGNED_STEP, ISO_STEPS, PATH_TEST, STEPS, TRACKING_STEPS
from hexapod_ros.core.calibration.design import DESIGNS
from hexapod_ros.core.errors import ConfigurationError, GeometryError, HexapodError, RequestError, ServiceUnanswered
from hexapod_ros.nodes.common import call_service, service_qos

#: steps `--steps` may name beyond the campaign's five (the ISO 9283 pose and path tests: `hexapod performance`)
EXTRA_STEPS = ISO_STEPS
CAMPAIGN_NODES = (*CELL_NODES, "tracker_ingester", "calibration", "recorder")


def _path_test_params(opts: dict[str, Any]) -> dict[str, str]:
    """The calibration node's path-test parameters from {cycles, paths, speeds, rated_speed} (any subset)."""
    from hexapod_ros.core.performance.path_test import PATHS

    out: dict[str, str] = {}
    if "cycles" in opts:
        c = opts["cycles"]
        if not (isinstance(c, int) and 1 <= c <= 1000):
            raise RequestError(f"path test cycles must be an integer in [1, 1000], got {c!r}")
        out["path_test_cycles"] = str(c)
    if "paths" in opts:
        paths = list(opts["paths"])
        if not paths or any(p not in PATHS for p in paths):
            raise RequestError(f"path test paths must be some of {', '.join(PATHS)}, got {paths}")
        out["path_test_paths"] = "[" + ", ".join(f"'{p}'" for p in paths) + "]"
    if "speeds" in opts:
        speeds = [float(v) for v in opts["speeds"]]
        if not speeds or any(not 0 < v <= 1 for v in speeds):
            raise RequestError(f"path test speeds must be fractions of the rated speed in (0, 1], got {speeds}")
        out["path_test_speeds"] = "[" + ", ".join(repr(v) for v in speeds) + "]"
    if "rated_speed" in opts:
        v = float(opts["rated_speed"])
        if not 0 < v <= 1:
            raise RequestError(f"the path test's rated speed must be in (0, 1] m/s, got {v}")
        out["path_test_rated_speed"] = repr(v)
    return out


def _node_args(args: dict[str, list[str]], geometry: str, as_built: str, sweep_share: float, validation_poses: int,
               run_id: str, bag_path: Path, topics: list[str] | None) -> dict[str, list[str]]:
    """The command-line parameters of each node of the campaign."""
    from hexapod_ros.cli.cell import as_built_args

    try:
        for name, more in as_built_args(as_built).items():
            args[name] = [*args.get(name, []), *more]
    except GeometryError as exc:
        raise GeometryError(f"--as-built: {exc}") from None
    if geometry:
        gpath = str(Path(geometry).resolve())
        if not Path(gpath).is_file():
            raise ConfigurationError(f"geometry file '{geometry}' does not exist")
        for name in ("kinematics_server", "workspace_guard", "trajectory_planner", "calibration"):
            args[name] = [*args.get(name, []), "-p", f"geometry_file:={gpath}"]
    args["calibration"] = [*args.get("calibration", []), "-p", f"sweep_share:={sweep_share}",
                           "-p", f"validation_poses:={validation_poses}", "-p", f"run_id:={run_id}"]
    rec = ["-p", f"bag_dir:={bag_path.parent}", "-p", f"run_id:={run_id}"]
    if topics:
        rec += ["-p", "topics:=[" + ",".join(f"'{t}'" for t in topics) + "]"]
    args["recorder"] = [*args.get("recorder", []), *rec]
    return args


def _run_steps(call: Any, steps: tuple[str, ...], result: dict[str, Any], say: Any) -> bool:
    """Enable the drives, then each step in order, each summary into result["steps"]; stops at the
    first failure. True when every step completed."""
    r = call(names.DRIVER_ENABLE, 30.0)
    say(f"  drives: {r.message}")
    ok = bool(r.success)
    for step in steps if ok else ():
        t = time.monotonic()
        # the full ISO path test (3 paths x 3 speeds x 10 cycles, down to 10 % speed) takes about half an hour
        r = call(names.calibration_service(step), 7200.0 if step == PATH_TEST else 900.0)
        try:
            summary = json.loads(r.message) if r.success else {"error": r.message}
        except json.JSONDecodeError:
            summary = {"message": r.message}
        result["steps"].append({"step": step, "success": bool(r.success), "seconds": time.monotonic() - t, **summary})
        say(f"  {step}: {'done' if r.success else 'FAILED'} in {time.monotonic() - t:.1f} s: "
            + (r.message if not r.success else summary_line(summary)))
        if not r.success:
            ok = False
            break
    return ok


def run_campaign(bag_dir: str = "bags", run_id: str = "", sweep_share: float = 1.0, validation_poses: int = 8,
                 topics: list[str] | None = None, say: Any = None, config: Path | None = None,
                 extra: dict[str, list[str]] | None = None, steps: tuple[str, ...] = STEPS,
                 geometry: str = "", as_built: str = "", namespace: str = "", console: bool = False,
                 pose_test_cycles: int = 30, path_test: dict[str, Any] | None = None,
                 test_tilt: float = 0.0, test_azimuth: float = 0.0, vap_cycles: int = -1,
                 controller: str = "sim", linuxcnc_wait: float = 0.0, tracker: str = "simulated",
                 tracker_address: str = "") -> dict[str, Any]:
    """Run the campaign (or some of its steps); returns {"bag": path, "steps": [...], "ok": bool}.

    console: start the operator console too (on a free port of 127.0.0.1; its address is said and
    returned as "console_url"), to watch the campaign in a browser.

    geometry: a (calibrated) geometry file loaded by the controller side (kinematics_server,
    workspace_guard, trajectory_planner, calibration); '' = the nominal model. The simulated
    machine (joint_driver_sim) is the as-built cell whatever the controller believes: `as_built` (a
    file of the format of config/as_built_sim.yaml; '' = that file).

    controller: the joint driver, 'sim' (joint_driver_sim) or 'linuxcnc' (joint_driver_linuxcnc on a LinuxCNC
    the cell starts; the as-built machine behind its simulated drives).

    test_tilt, test_azimuth (rad): the pose and path tests' cube and orientation tilted from the work
    orientation (0: level). vap_cycles: the pose test's approaches of P1, P2, P4 from each of +x, +y, +z
    (vAP; -1: as many as pose_test_cycles, 0: none)."""
    known = (*STEPS, DESIGNED_STEP, *EXTRA_STEPS)
    bad = [s for s in steps if s not in known]
    if bad or not steps:
        raise RequestError(f"unknown campaign steps {bad} (known: {', '.join(known)})")
    if not (isinstance(pose_test_cycles, int) and 1 <= pose_test_cycles <= 1000):
        raise RequestError(f"pose_test_cycles must be an integer in [1, 1000], got {pose_test_cycles!r}")
    if not (isinstance(vap_cycles, int) and -1 <= vap_cycles <= 100):
        raise RequestError(f"vap_cycles must be an integer in [-1, 100], got {vap_cycles!r}")
    from hexapod_ros.core.performance.pose_test import check_test_tilt

    check_test_tilt(test_tilt, test_azimuth)  # before a node starts
    import rclpy
    import rclpy.utilities
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger

    say = say or (lambda s: print(s, file=sys.stderr, flush=True))
    run_id = run_id or time.strftime("run-%Y%m%d-%H%M%S", time.gmtime())
    bag_path = Path(bag_dir).resolve() / run_id
    if bag_path.exists():
        raise FileExistsError(f"bag '{bag_path}' already exists; choose another --run-id")
    from hexapod_ros.cli.cell import merge_args, tracker_args

    args = _node_args(merge_args(dict(extra or {}), tracker_args(tracker, tracker_address)), geometry, as_built,
                      sweep_share, validation_poses, run_id, bag_path, topics)
    args["calibration"].extend(["-p", f"pose_test_cycles:={pose_test_cycles}",
                                "-p", f"pose_test_direction_cycles:={vap_cycles}", "-p", f"test_cube_tilt:={test_tilt!r}",
                                "-p", f"test_cube_azimuth:={test_azimuth!r}"])
    for key, value in _path_test_params(path_test or {}).items():
        args["calibration"].extend(["-p", f"{key}:={value}"])
    if (path_test or {}).get("six_dof"):  # the tracker follows a 6-DoF target: the three reflectors at once
        args.setdefault("tracker_ingester", []).extend(
            ["-p", "continuous_targets:=['platform_reflector_1', 'platform_reflector_2', 'platform_reflector_3']"])
    if any(s in TRACKING_STEPS for s in steps):
        # the tracker follows the platform on the move (paths, the pose test's approaches): the simulated
        # cell's truth at the rate of its servo batches (50 Hz; 20 Hz otherwise: at rest nothing needs more)
        args.setdefault("joint_driver_sim", []).extend(["-p", "ground_truth_rate:=50.0"])
    nodes: tuple[str, ...] = CAMPAIGN_NODES
    if console:
        nodes = (*nodes, "operator_console")
        args.setdefault("operator_console", []).extend(["-p", "port:=0", "-p", f"bag_dir:={bag_path.parent}"])
    from hexapod_ros.cli.cell import scope_discovery

    scope_discovery("hexapod campaign")
    cell = Cell(config, log_dir=bag_path.parent / f"{run_id}-logs", nodes=nodes, extra_args=args,
                namespace=namespace, controller=controller, linuxcnc_wait=linuxcnc_wait)
    result: dict[str, Any] = {"bag": str(bag_path), "run_id": run_id, "steps": [], "ok": False}
    own_context = not rclpy.utilities.ok()
    if own_context:
        rclpy.init()
    node = rclpy.create_node(f"hexapod_campaign_{os.getpid()}", namespace=cell.namespace)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    if tracker == "operator":  # the terminal shows what the operator is asked, as the console does
        from hexapod_ros.cli.tracker import follow_prompt

        follow_prompt(node, say)

    def call(name: str, timeout: float) -> Any:
        # a step moves the machine and records: sent once, never repeated (call_service waits until
        # the service is matched both ways first); enabling the drives is idempotent
        cli = node.create_client(Trigger, name, qos_profile=service_qos())
        try:
            return call_service(node, ex, cli, Trigger.Request(), timeout, idempotent=name.endswith("/enable"))
        except ServiceUnanswered as exc:
            raise RuntimeError(f"{exc} (see the logs in {cell.log_dir})") from None

    cell.start()
    t0 = time.monotonic()
    try:
        say(f"campaign {run_id}: cell, tracker, calibration and recorder started; bag {bag_path}")
        if console:
            from hexapod_ros.cli.cell import console_url

            result["console_url"] = console_url(cell)
            say(f"operator console at {result['console_url']} (open it in a browser to watch the campaign)"
                if result["console_url"] else "the operator console did not start (see its log)")
        # wait until every node serves, then let the start-up load (seven processes importing numpy
        # and scipy on a small machine) die down before the first motion
        for srv in (names.DRIVER_ENABLE, names.TRACKER_MEASURE, names.CHECK_TRAJECTORY,
                    *(names.calibration_service(s) for s in steps)):
            end = time.monotonic() + 60.0
            while not any(name == node.resolve_service_name(srv) for name, _ in node.get_service_names_and_types()) \
                    and time.monotonic() < end:
                time.sleep(0.1)
        time.sleep(3.0)
        result["ok"] = _run_steps(call, steps, result, say)
        result["seconds"] = time.monotonic() - t0
    finally:
        ex.shutdown(timeout_sec=2.0)
        node.destroy_node()  # type: ignore[no-untyped-call]
        if own_context:
            rclpy.utilities.try_shutdown()
        codes = cell.stop()
        result["exit_codes"] = codes
    say(f"campaign {'complete' if result['ok'] else 'stopped'} in {result.get('seconds', 0):.1f} s; bag: {bag_path}")
    return result


def register(sub: Any) -> None:
    camp = sub.add_parser("campaign", help="run the calibration campaign on the simulated cell, recorded to bags/<run-id>")
    camp.add_argument("--bag-dir", default="bags", help="directory of the run bags (default bags/)")
    camp.add_argument("--run-id", default="", help="bag name (default run-<UTC time>)")
    camp.add_argument("--sweep-share", type=float, default=1.0, help="share of the furthest sweeps used, (0, 1] (default 1)")
    camp.add_argument("--validation-poses", type=int, default=8, help="poses of the accuracy check (default 8)")
    camp.add_argument("--topics", default="", help="comma-separated topics to record (default: the recorder's list)")
    camp.add_argument("--steps", default="", help="comma-separated steps to run (default: all five, in order; "
                      "also pose_test and path_test, the ISO 9283 pose and path tests: `hexapod performance BAG`)")
    camp.add_argument("--pose-test-cycles", type=int, default=30, help="cycles of the pose test (default 30)")
    camp.add_argument("--vap-cycles", type=int, default=-1, help="the pose test's approaches of P1, P2, P4 from each of "
                      "+x, +y, +z for vAP (ISO 9283 §7.3; default -1: as many as --pose-test-cycles; 0: none)")
    camp.add_argument("--path-test-cycles", type=int, default=10, help="cycles of each path and speed of the path test "
                      "(default 10)")
    camp.add_argument("--path-test-paths", default="linear,circle,corner", help="paths of the path test (default "
                      "linear,circle,corner)")
    camp.add_argument("--path-test-speeds", default="100,50,10", help="speeds of the path test, %% of the rated speed "
                      "(default 100,50,10)")
    camp.add_argument("--path-test-rated-speed", type=float, default=150.0, help="the rated TCP speed of the path "
                      "test, mm/s (default 150)")
    camp.add_argument("--six-dof", action="store_true", help="the tracker follows a six-degree-of-freedom target "
                      "in continuous mode (the TCP and its orientation on the move) instead of one reflector")
    camp.add_argument("--test-tilt", type=float, default=0.0, metavar="DEG", help="the pose and path tests' cube "
                      "and orientation tilted by DEG from the work orientation (default 0: level, the paper's)")
    camp.add_argument("--test-azimuth", type=float, default=0.0, metavar="DEG", help="the azimuth of --test-tilt's "
                      "axis (default 0)")
    camp.add_argument("--geometry", metavar="FILE", default="",
                      help="(calibrated) geometry the controller nodes load (default: nominal)")
    camp.add_argument("--as-built", metavar="FILE", default="",
                      help="the simulated machine (format of config/as_built_sim.yaml; default: that file)")
    camp.add_argument("--namespace", default="", help="run the cell in this ROS namespace (default: the root)")
    add_linuxcnc_wait(camp)
    camp.add_argument("--controller", choices=("sim", "linuxcnc"), default="sim",
                      help="the joint driver: sim (default) or linuxcnc (LinuxCNC started with the driver "
                           "configuration; the as-built machine behind its simulated drives)")
    add_tracker_options(camp)
    camp.add_argument("--console", action="store_true", help="start the operator console too (a free port of "
                      "127.0.0.1; its address is printed) to watch the campaign in a browser")
    camp.add_argument("--region", default="workspace", metavar="REGION",
                      help="where a designed campaign's criterion averages the predicted position error: workspace (the "
                           "whole workspace the guard passes, default), accuracy-check (the validation poses' region, "
                           "60 %% of the sweeps, tilts to 4 deg), or a CSV file of poses with the header "
                           "x_mm,y_mm,z_mm,phi_deg,theta_deg,sigma_deg")
    camp.add_argument("--design-seed", type=int, default=30, metavar="N", help="the seed of a designed campaign's "
                      "candidate rays and exchange starts (default 30: the calibration node's design_seed)")
    camp.add_argument("--design", choices=DESIGNS, default="paper", help="the campaign's poses: paper (the paper's "
                      "sweeps and stroke levels, default) or optimal (chosen for the identification within "
                      "--time-budget-min; the reflectors measured)")
    camp.add_argument("--time-budget-min", type=float, default=None, metavar="MIN", help="an optimal design's tracker "
                      "time for its identification poses, min (moves, settling, shots, 45 s of the technician a pose)")
    camp.add_argument("--predict-only", action="store_true", help="measure nothing: the design's tracker time, its "
                      "observability indices and its predicted accuracy from the nominal model (no cell started)")
    camp.add_argument("--draws", type=int, default=200, help="with --predict-only: Monte Carlo draws (default 200)")
    camp.add_argument("--report", metavar="DIR", default="", help="with --predict-only: write the prediction's map "
                      "(PNG) and a Markdown summary there")
    camp.add_argument("--json", action="store_true", help="print the result as JSON")
    camp.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """`hexapod campaign`: 0 every step done, 1 a step failed on the machine, 2 bad input."""
    if not 0 < args.sweep_share <= 1 or args.validation_poses < 1:
        raise CliError(f"--sweep-share must be in (0, 1] and --validation-poses >= 1, got {args.sweep_share}, "
                       f"{args.validation_poses}")
    budget_s = _budget_s(args)
    if not 10 <= args.draws <= 100_000:
        raise CliError(f"--draws must be in [10, 100000], got {args.draws}")
    if args.predict_only:
        return _predict_only(args, budget_s)
    try:
        topics = [t.strip() for t in args.topics.split(",") if t.strip()] or None
        steps = tuple(t.strip() for t in args.steps.split(",") if t.strip())
        try:
            speeds = [float(v) / 100.0 for v in args.path_test_speeds.split(",") if v.strip()]
        except ValueError:
            raise CliError(f"--path-test-speeds must be comma-separated percentages, got '{args.path_test_speeds}'") \
                from None
        path_test = {"cycles": args.path_test_cycles, "speeds": speeds, "rated_speed": args.path_test_rated_speed * 1e-3,
                     "paths": [p.strip() for p in args.path_test_paths.split(",") if p.strip()], "six_dof": args.six_dof}
        if args.design == "optimal" and steps and any(st in STEPS[1:-1] for st in steps):
            raise CliError(f"--design optimal measures {DESIGNED_STEP} instead of the paper's sweeps; --steps "
                           f"{','.join(steps)} names some of them")
        extra: dict[str, list[str]] = {}
        if budget_s is not None:
            extra["calibration"] = ["-p", f"design_time_budget:={budget_s!r}", "-p", f"design_seed:={args.design_seed}",
                                    "-p", f"design_region:={region_arg(args.region)}"]
        res = run_campaign(args.bag_dir, args.run_id, args.sweep_share, args.validation_poses, topics, extra=extra,
                           geometry=args.geometry, steps=steps or CAMPAIGN_STEPS[args.design], as_built=args.as_built,
                           namespace=args.namespace, console=args.console, pose_test_cycles=args.pose_test_cycles,
                           path_test=path_test, test_tilt=math.radians(args.test_tilt),
                           test_azimuth=math.radians(args.test_azimuth), vap_cycles=args.vap_cycles,
                           controller=args.controller, linuxcnc_wait=args.wait_for_linuxcnc, tracker=args.tracker,
                           tracker_address=args.tracker_address)
    except (FileExistsError, RuntimeError) as exc:
        raise CliError(str(exc)) from None
    res["tracker_time_s"] = sum(float(st.get("tracker_time_s", 0.0)) for st in res["steps"])
    try:
        # a campaign with a designed_poses step has a designed identification, whatever --design says
        ran = "optimal" if any(st["step"] == DESIGNED_STEP for st in res["steps"]) else args.design
        planned = _design(args, budget_s, ran)
        res["design"] = {k: v for k, v in planned.summary().items() if k != "time"}
        designed = next((st for st in res["steps"] if st["step"] == DESIGNED_STEP), None)
        if designed is not None and designed.get("fingerprint") not in (None, res["design"]["fingerprint"]):
            res.setdefault("warnings", []).append(
                "the calibration node's design differs from the one planned here (another geometry or guard limits): "
                "its step summary is the record")
    except HexapodError as exc:
        res["design"] = {"design": args.design, "error": str(exc)}
    if args.json:
        print(json_out.dumps(res))
    else:
        print(f"tracker time {res['tracker_time_s'] / 60:.1f} min (time model), design {res['design']['design']}")
    return 0 if res["ok"] else 1


def _budget_s(args: argparse.Namespace) -> float | None:
    """The designed identification's budget, s: needed by --design optimal, allowed with a designed_poses step."""
    m = args.time_budget_min
    designed_step = DESIGNED_STEP in [t.strip() for t in (args.steps or "").split(",")]
    if args.design == "optimal" or (m is not None and designed_step):
        if m is None or not (math.isfinite(m) and 1.0 <= m <= 600.0):
            raise CliError(f"--design optimal needs --time-budget-min in [1, 600] (minutes), got {m}")
        return float(m) * 60.0
    if m is not None:
        raise CliError(f"--time-budget-min applies to --design optimal or to --steps with {DESIGNED_STEP}")
    return None


def _guard_of(args: argparse.Namespace) -> Any:
    """The guard the campaign plans within: the geometry the controller loads and the guard's limits from the cell's
    parameters file (the file the guard node reads)."""
    from hexapod_ros.core.config_file import read_yaml_file
    from hexapod_ros.core.model.cell_model import load_cell_model
    from hexapod_ros.core.motion.guard import GUARD_LIMIT_PARAMETERS, Guard, guard_limits_from
    from hexapod_ros.resources import config_dir, geometry_path

    data = read_yaml_file(config_dir() / "cell.yaml", "cell parameters")
    section: Any = next((v for k, v in (data or {}).items() if str(k).endswith("workspace_guard")), {}) or {}
    params = (section.get("ros__parameters") or {}) if isinstance(section, dict) else {}
    limits = guard_limits_from({k: v for k, v in params.items() if k in GUARD_LIMIT_PARAMETERS})
    return Guard(load_cell_model(geometry_path(args.geometry)).kin, limits)


def _design(args: argparse.Namespace, budget_s: float | None, design: str = "") -> Any:
    from hexapod_ros.core.calibration.design import design_campaign

    return design_campaign(_guard_of(args), design or args.design, budget_s, validation=args.validation_poses,
                           sweep_share=args.sweep_share, seed=args.design_seed, region=region_arg(args.region))


def region_arg(region: str) -> str:
    """--region: a named region as it is, a file as its absolute path (the calibration node runs elsewhere)."""
    from hexapod_ros.core.calibration.design import REGIONS

    return region if region in REGIONS else str(Path(region).resolve())


def _predict_only(args: argparse.Namespace, budget_s: float | None) -> int:
    """The design's plan, tracker time, indices and predicted accuracy (linear and Monte Carlo) from the nominal model,
    before any pose is measured."""
    from hexapod_ros.core.calibration.design import ClosureModel, MeasurementModel
    from hexapod_ros.core.calibration.prediction import map_poses, predict_before, predict_monte_carlo

    try:
        guard = _guard_of(args)
        planned = _design(args, budget_s)
        model, mm = ClosureModel.nominal(guard.kin), MeasurementModel()
        where = map_poses(guard)
        linear = predict_before(model, planned.identification_poses, mm, where)
        mc, _ = predict_monte_carlo(model, planned.identification_poses, mm, where, draws=args.draws)
    except HexapodError as exc:
        raise CliError(str(exc)) from None
    out = {**planned.summary(), "predict_only": True,
           "prediction": {"linear": linear.summary(), "monte_carlo": mc.summary(),
                          "note": "the identified model's own error (the tracker's through the identification), "
                                  "before any pose is measured: errors the model does not describe come on top"}}
    if args.report:
        from hexapod_ros.cli.calibration_report import write_prediction_map

        rep = Path(args.report)
        rep.mkdir(parents=True, exist_ok=True)
        write_prediction_map(linear, rep / "predicted_accuracy.png",
                             f"Predicted accuracy of a {args.design} campaign (before measuring)")
        out["report"] = str(rep / "predicted_accuracy.png")
    if args.json:
        print(json_out.dumps(out))
    else:
        t = out["time"]
        o = out["indices"]
        print(f"{args.design} campaign: {out['identification_poses']} identification poses, identification "
              f"{t['identification_time_s'] / 60:.1f} min, whole campaign {t['tracker_time_s'] / 60:.1f} min of "
              "tracker time (time model)")
        print(f"  D-criterion {out['d_criterion']:.3f}; O1 {o['O1']:.4g}, O2 {o['O2']:.4g}, O3 {o['O3']:.4g}, "
              f"O4 {o['O4']:.4g}, O5 {o['O5']:.4g}")
        lin, m = out["prediction"]["linear"], out["prediction"]["monte_carlo"]
        print(f"  predicted position error (95 % bound, level workspace at home height): median "
              f"{lin['position_error_95_median_mm']:.4f} mm, largest {lin['position_error_95_mm']:.4f} mm (linear); "
              f"{m['position_error_95_median_mm']:.4f} / {m['position_error_95_mm']:.4f} mm (Monte Carlo, "
              f"{m['draws']} draws)")
    return 0
