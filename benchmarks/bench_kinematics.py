"""Kinematics benchmarks (issue 2). Prints one JSON object.

- batch IK throughput (from T&T angles and from rotation matrices) vs a per-pose Python loop and
  a plain vectorised numpy version, same run, one core (BLAS pinned to one thread);
- FK iterations and batch throughput from the previous pose along a 1 kHz path and from home;
- FK never wrong silently: 10^4 random reachable poses from home and from the previous pose;
- solve_ik service round trip vs a bare rclpy echo service (std_srvs/Trigger-like) in the same run.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # "one core": before numpy is imported
os.environ.setdefault("OMP_NUM_THREADS", "1")

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros.core.model.geometry import load_geometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import rotation_angle_between, tt_to_matrix
from hexapod_ros.resources import default_geometry_file


def best_of(fn: Any, repeats: int = 5) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def random_poses(kin: Kinematics, n: int, rng: np.random.Generator, span: float = 0.2, tilt: float = 0.3):  # type: ignore[no-untyped-def]
    xyz = kin.home_position + rng.uniform(-span, span, (n, 3))
    return xyz, rng.uniform(-np.pi, np.pi, n), rng.uniform(0, tilt, n), rng.uniform(-tilt, tilt, n)


def bench_ik(kin: Kinematics) -> dict[str, Any]:
    rng = np.random.default_rng(0)
    n = 1_000_000
    xyz, ph, th, sg = random_poses(kin, n, rng)
    r = tt_to_matrix(ph, th, sg)
    kin.leg_lengths_tt(xyz[:1000], ph[:1000], th[:1000], sg[:1000])
    t_tt = best_of(lambda: kin.leg_lengths_tt(xyz, ph, th, sg))
    t_tt_numpy = best_of(lambda: kin.leg_lengths_tt_numpy(xyz, ph, th, sg))
    t_rot = best_of(lambda: kin.leg_lengths(xyz, r))
    a, b = kin.geometry.base_joints, kin.geometry.platform_joints

    def plain_numpy() -> np.ndarray:  # the textbook vectorised version
        rr = tt_to_matrix(ph, th, sg)
        legs = xyz[:, None, :] + np.einsum("nkj,ij->nik", rr, b) - a[None]
        return np.linalg.norm(legs, axis=2)

    t_plain = best_of(plain_numpy, 2)
    m = 20_000

    def loop() -> None:
        for k in range(m):
            rk = tt_to_matrix(ph[k], th[k], sg[k])
            np.linalg.norm(xyz[k] + b @ rk.T - a, axis=1)

    t_loop = best_of(loop, 1) * n / m
    return {
        "poses": n,
        "batch_from_tt_poses_per_s": n / t_tt,
        "batch_from_tt_numpy_twin_poses_per_s": n / t_tt_numpy,
        "batch_from_rotation_poses_per_s": n / t_rot,
        "plain_numpy_poses_per_s": n / t_plain,
        "python_loop_poses_per_s": n / t_loop,
        "speedup_vs_loop": t_loop / t_tt,
        "target_poses_per_s": 3.1e6,
        "reference": "genhexkins itself, same poses, same run: benchmarks/bench_genhexkins.py",
    }


def bench_fk(kin: Kinematics) -> dict[str, Any]:
    rng = np.random.default_rng(1)
    # a 1 kHz path: 0.2 m/s, 30 deg/s -> the previous pose is 0.2 mm / 0.03 deg away
    n = 100_000
    t = np.arange(n) * 1e-3
    w = 2 * np.pi / 5.0
    p = kin.home_position + np.column_stack([0.12 * np.sin(w * t), 0.12 * np.cos(w * t) - 0.12, 0.04 * np.sin(2 * w * t)])
    r = tt_to_matrix(w * t, np.radians(6) * np.sin(0.5 * w * t) ** 2, np.radians(4) * np.sin(w * t))
    lengths = kin.leg_lengths(p, r)
    res = kin.forward(lengths[1:], p[:-1], r[:-1])
    t_prev = best_of(lambda: kin.forward(lengths[1:], p[:-1], r[:-1]), 3)
    prev_iters = res.iterations[res.success]

    xyz, ph, th, sg = random_poses(kin, 60_000, rng, span=0.25, tilt=0.35)
    rr = tt_to_matrix(ph, th, sg)
    ll = kin.leg_lengths(xyz, rr)
    inside = np.all((ll >= kin.geometry.stroke_min) & (ll <= kin.geometry.stroke_max), axis=1)
    xyz, rr, ll = xyz[inside][:10_000], rr[inside][:10_000], ll[inside][:10_000]
    home = kin.forward(ll)
    t_home = best_of(lambda: kin.forward(ll), 3)

    # never wrong silently: from home, and from a previous pose 2 mm / 0.2 deg away
    def audit(fk: Any, ref_p: np.ndarray, ref_r: np.ndarray, lengths_in: np.ndarray) -> dict[str, Any]:
        ok = fk.success
        a, b = kin.geometry.base_joints, kin.geometry.platform_joints
        # independent reproduction of the lengths, one leg at a time
        legs = fk.position[ok][:, None, :] + np.einsum("nkj,ij->nik", fk.rotation[ok], b) - a[None]
        err = np.abs(np.linalg.norm(legs, axis=2) - lengths_in[ok])
        off_true = np.linalg.norm(fk.position[ok] - ref_p[ok], axis=1)
        return {"poses": len(ok), "returned": int(ok.sum()), "reported_failures": int((~ok).sum()),
                "max_leg_residual_mm": float(err.max() * 1e3) if err.size else 0.0,
                "returned_within_1e-9_mm": bool(err.size == 0 or err.max() * 1e3 <= 1e-9),
                "max_distance_to_true_pose_mm": float(off_true.max() * 1e3) if off_true.size else 0.0,
                "max_rotation_to_true_pose_deg": float(np.degrees(rotation_angle_between(fk.rotation[ok], ref_r[ok]).max()))
                if off_true.size else 0.0}

    # one solve at a time, as kinematics_server does per joint state (seeded with the previous pose)
    m = 2000
    t_single = best_of(lambda: [kin.forward(lengths[k + 1], p[k], r[k]) for k in range(m)], 3) / m
    t_single_numpy = best_of(lambda: [kin._newton_one(lengths[k + 1], p[k].copy(), r[k].copy(), 1e-12, 30, True)
                                      for k in range(m)], 3) / m

    seed_p = xyz + rng.normal(0, 2e-3, xyz.shape)
    seed_r = tt_to_matrix(*[rng.normal(0, np.radians(0.2), len(xyz)) for _ in range(3)]) @ rr
    from_prev = kin.forward(ll, seed_p, seed_r)
    return {
        "from_previous_pose_1kHz_path": {
            "solves": int(n - 1), "success_rate": float(res.success.mean()),
            "status_histogram": np.bincount(res.status, minlength=7).tolist(),
            "iterations_mean": float(prev_iters.mean()), "iterations_max": int(prev_iters.max()),
            "iterations_histogram": np.bincount(prev_iters).tolist(),
            "solves_per_s": (n - 1) / t_prev, "target_iterations": 3, "target_solves_per_s": 3e5,
            "single_solve_us": t_single * 1e6,
            "single_solve_numpy_twin_us": t_single_numpy * 1e6,
            "target_single_solve_us": 50.0,
        },
        "from_home_random_reachable": {
            "solves": len(ll), "success_rate": float(home.success.mean()),
            "iterations_mean": float(home.iterations[home.success].mean()),
            "iterations_max": int(home.iterations[home.success].max()), "solves_per_s": len(ll) / t_home,
        },
        "reference_genhexkins_c": "benchmarks/bench_genhexkins.py (same poses, same run)",
        "never_wrong_silently": {"from_home": audit(home, xyz, rr, ll), "from_previous": audit(from_prev, xyz, rr, ll)},
    }


def bench_guard_single(kin: Kinematics) -> dict[str, Any]:
    """One pose through Guard.check (the compiled kernel), next to the numpy batch check of one pose
    and the batch check's cost per pose, same run."""
    from hexapod_ros.core.motion.guard import Guard

    g = Guard(kin)
    rng = np.random.default_rng(5)
    xyz, ph, th, sg = random_poses(kin, 2000, rng, span=0.15, tilt=0.2)
    rr = tt_to_matrix(ph, th, sg)
    g.check(xyz[0], rr[0])
    t_one = best_of(lambda: [g.check(xyz[k], rr[k]) for k in range(2000)], 3) / 2000
    t_np = best_of(lambda: [g.check_batch(xyz[k], rr[k]) for k in range(500)], 3) / 500
    n = 100_000
    bx, bph, bth, bsg = random_poses(kin, n, rng, span=0.15, tilt=0.2)
    br = tt_to_matrix(bph, bth, bsg)
    t_batch = best_of(lambda: g.check_batch(bx, br), 2) / n
    return {"single_pose_check_us": t_one * 1e6, "single_pose_numpy_batch_path_us": t_np * 1e6,
            "batch_check_us_per_pose": t_batch * 1e6, "target_single_pose_us": 50.0}


ECHO = r'''
import rclpy
from std_srvs.srv import Trigger
from hexapod_interfaces.srv import SolveIK
rclpy.init()
n = rclpy.create_node("bare_echo_service")
def trigger(req, resp):
    resp.success = True
    return resp
def echo_ik(req, resp):
    resp.reachable = True
    return resp
n.create_service(Trigger, "/bench/bare_echo", trigger)
n.create_service(SolveIK, "/bench/echo_solve_ik_type", echo_ik)
try:
    rclpy.spin(n)
except BaseException:
    pass
'''


def bench_service(samples: int = 400) -> dict[str, Any]:
    """Median round trip of solve_ik next to bare echo services, calls interleaved (A B C A B C ...).

    Each service gets its own client node and executor: rclpy's per-call cost grows with the
    entities on the calling node, which would bias whichever service is measured later.
    """
    import rclpy
    from hexapod_interfaces.srv import SolveIK
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger

    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get("ROS_DOMAIN_ID", str(100 + os.getpid() % 50)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    logdir = Path(tempfile.mkdtemp(prefix="bench_"))
    exe = Path(sys.executable).parent / "kinematics_server"
    procs = [subprocess.Popen([str(exe)], env=env, stdout=open(logdir / "ks.log", "wb"), stderr=subprocess.STDOUT),
             subprocess.Popen([sys.executable, "-c", ECHO], env=env, stdout=open(logdir / "echo.log", "wb"),
                              stderr=subprocess.STDOUT)]
    rclpy.init()
    setups = []
    try:
        for label, srv, name, make in (
            ("bare_echo_trigger", Trigger, "/bench/bare_echo", Trigger.Request),
            ("bare_echo_solve_ik_type", SolveIK, "/bench/echo_solve_ik_type", lambda: _ik_req(SolveIK)),
            ("solve_ik", SolveIK, "/hexapod/kinematics/solve_ik", lambda: _ik_req(SolveIK)),
        ):
            node = rclpy.create_node("bench_client_" + label)
            ex = SingleThreadedExecutor()
            ex.add_node(node)
            cli = node.create_client(srv, name)
            if not cli.wait_for_service(timeout_sec=30.0):
                raise RuntimeError(f"{name} did not come up (logs in {logdir})")
            setups.append((label, node, ex, cli, make, []))
        for k in range(samples + 20):
            for _label, _node, ex, cli, make, times in setups:
                req = make()
                t = time.perf_counter()
                fut = cli.call_async(req)
                ex.spin_until_future_complete(fut, timeout_sec=5.0)
                if k >= 20:  # warm-up
                    times.append((time.perf_counter() - t) * 1e3)
        out: dict[str, Any] = {}
        for label, *_rest, times in setups:
            arr = np.array(times)
            out[label] = {"median_ms": float(np.median(arr)), "p90_ms": float(np.percentile(arr, 90)),
                          "p99_ms": float(np.percentile(arr, 99))}
        out["solve_ik_median_over_bare"] = out["solve_ik"]["median_ms"] / out["bare_echo_trigger"]["median_ms"]
        out["target_ratio"] = 1.5
        out["samples"] = samples
        return out
    finally:
        for _label, node, ex, *_ in setups:
            ex.shutdown()
            node.destroy_node()
        rclpy.shutdown()
        for pr in procs:
            pr.send_signal(2)
            try:
                pr.wait(10)
            except subprocess.TimeoutExpired:
                pr.kill()


def _ik_req(srv: Any) -> Any:
    req = srv.Request()
    req.pose.position.x, req.pose.position.y, req.pose.position.z = 0.02, -0.01, 1.2
    return req


def main() -> int:
    kin = Kinematics(load_geometry(default_geometry_file()))
    result: dict[str, Any] = {"benchmark": "kinematics", "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}
    print("ik ...", file=sys.stderr)
    result["ik"] = bench_ik(kin)
    print("fk ...", file=sys.stderr)
    result["fk"] = bench_fk(kin)
    print("guard, one pose ...", file=sys.stderr)
    result["guard"] = bench_guard_single(kin)
    print("service round trip ...", file=sys.stderr)
    result["service"] = bench_service()
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
