"""hexapod_ros's kinematics side by side with LinuxCNC's genhexkins (issue 11). Prints one JSON object.

genhexkins is the hexapod kinematics module of LinuxCNC (C). This benchmark does not carry its code:
it takes the compiled module of a LinuxCNC install (`$GENHEXKINS_SO`, else
/usr/lib/linuxcnc/modules/genhexkins.so, else it extracts that one file from Debian's
`linuxcnc-uspace` package with `apt-get download` into benchmarks/.cache/), builds a small C driver
of ours (benchmarks/genhexkins/: a HAL/RTAPI stand-in and a timing loop, gcc -O2, one thread) and
runs both on the same 10 000 poses of the nominal MOOG FCS 5000E:

- IK: genhexkins' kinematicsInverse one pose at a time in C vs our batch IK from T&T angles (compiled
  kernel) and from rotation matrices, and our single-pose IK;
- FK: kinematicsForward from a seed 2 mm / 0.2 deg off each pose, vs our batch FK and our single-pose
  FK from the same seeds (genhexkins' stop rule set to 1e-9 mm, ours 1e-12 m: the same);
- agreement: the largest difference of the two IKs' leg lengths and of the two FKs' poses (an
  independent implementation of the same mathematics).
If no module can be had, the JSON says why and the comparison is skipped (exit 0).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros.core.model.geometry import load_geometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import tt_to_matrix
from hexapod_ros.resources import default_geometry_file

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_kinematics import best_of  # noqa: E402  (one timing helper for the kinematics benchmarks)

CACHE = HERE / ".cache"
MODULE_IN_DEB = "usr/lib/linuxcnc/modules/genhexkins.so"
N_POSES = 10_000


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def find_module() -> tuple[Path | None, str]:
    env = os.environ.get("GENHEXKINS_SO")
    if env:
        return (Path(env), f"$GENHEXKINS_SO={env}") if Path(env).is_file() else (None, f"$GENHEXKINS_SO={env}: no such file")
    installed = Path("/") / MODULE_IN_DEB
    if installed.is_file():
        return installed, "installed LinuxCNC"
    cached = CACHE / "genhexkins.so"
    if cached.is_file():
        return cached, f"extracted earlier from Debian's linuxcnc-uspace ({cached})"
    if not shutil.which("apt-get") or not shutil.which("dpkg-deb"):
        return None, "no LinuxCNC install, and no apt-get/dpkg-deb to fetch Debian's linuxcnc-uspace"
    work = Path(tempfile.mkdtemp(prefix="genhexkins_"))
    try:
        say("bench_genhexkins: apt-get download linuxcnc-uspace (about 22 MB, once) ...")
        res = subprocess.run(["apt-get", "download", "linuxcnc-uspace"], cwd=work, capture_output=True, text=True,
                             timeout=600)
        debs = sorted(work.glob("linuxcnc-uspace_*.deb"))
        if res.returncode != 0 or not debs:
            return None, f"apt-get download linuxcnc-uspace failed: {res.stderr.strip()[-300:]}"
        subprocess.run(["dpkg-deb", "-x", str(debs[0]), str(work / "x")], check=True, capture_output=True)
        CACHE.mkdir(exist_ok=True)
        shutil.copy2(work / "x" / MODULE_IN_DEB, cached)
        (CACHE / "genhexkins.source").write_text(debs[0].name + "\n")
        return cached, f"extracted from Debian's {debs[0].name}"
    except (OSError, subprocess.SubprocessError) as exc:
        return None, f"could not extract genhexkins.so from linuxcnc-uspace: {exc}"
    finally:
        shutil.rmtree(work, ignore_errors=True)


def build_driver(out_dir: Path) -> Path:
    exe = out_dir / "bench_genhexkins"
    src = HERE / "genhexkins"
    subprocess.run(["gcc", "-O2", "-o", str(exe), str(src / "bench_genhexkins.c"), str(src / "hal_stand_in.c"),
                    "-rdynamic", "-ldl"], check=True, capture_output=True, text=True)
    return exe


def rpy_of(r: np.ndarray) -> np.ndarray:
    """EmcPose a, b, c (rad) of rotations (N, 3, 3): R = Rz(c) Ry(b) Rx(a)."""
    b = -np.arcsin(np.clip(r[:, 2, 0], -1.0, 1.0))
    a = np.arctan2(r[:, 2, 1], r[:, 2, 2])
    c = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    return np.column_stack([a, b, c])


def rot_of_rpy(abc: np.ndarray) -> np.ndarray:
    """Rz(c) Ry(b) Rx(a) of (N, 3) rad, by composition (independent of rpy_of)."""
    def rx(t: np.ndarray) -> np.ndarray:
        c, s, o, z = np.cos(t), np.sin(t), np.ones_like(t), np.zeros_like(t)
        return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)

    def ry(t: np.ndarray) -> np.ndarray:
        c, s, o, z = np.cos(t), np.sin(t), np.ones_like(t), np.zeros_like(t)
        return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)

    def rz(t: np.ndarray) -> np.ndarray:
        c, s, o, z = np.cos(t), np.sin(t), np.ones_like(t), np.zeros_like(t)
        return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)

    return rz(abc[:, 2]) @ ry(abc[:, 1]) @ rx(abc[:, 0])


def poses(kin: Kinematics) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(11)
    g = kin.geometry
    p_list, r_list, l_list = [], [], []
    while sum(len(p) for p in p_list) < N_POSES:
        xyz = kin.home_position + rng.uniform(-0.2, 0.2, (20_000, 3))
        ph, th, sg = rng.uniform(-np.pi, np.pi, 20_000), rng.uniform(0, 0.3, 20_000), rng.uniform(-0.3, 0.3, 20_000)
        r = tt_to_matrix(ph, th, sg)
        ll = kin.leg_lengths(xyz, r)
        ok = np.all((ll >= g.stroke_min) & (ll <= g.stroke_max), axis=1)
        p_list.append(xyz[ok]), r_list.append(r[ok]), l_list.append(ll[ok])
    xyz, r, ll = (np.concatenate(a)[:N_POSES] for a in (p_list, r_list, l_list))
    seed_p = xyz + rng.normal(0, 2e-3, xyz.shape)
    seed_r = tt_to_matrix(*[rng.normal(0, np.radians(0.2), N_POSES) for _ in range(3)]) @ r
    return {"p": xyz, "r": r, "lengths": ll, "seed_p": seed_p, "seed_r": seed_r}


def run_genhexkins(module: Path, kin: Kinematics, ps: dict[str, np.ndarray]) -> dict[str, Any]:
    work = Path(tempfile.mkdtemp(prefix="genhexkins_run_"))
    try:
        exe = build_driver(work)
        g = kin.geometry
        mm = 1e3
        lines = [" ".join(f"{v:.17g}" for v in row) for row in np.vstack([g.base_joints, g.platform_joints]) * mm]
        lines.append(str(N_POSES))
        pose6 = np.column_stack([ps["p"] * mm, np.degrees(rpy_of(ps["r"]))])
        seed6 = np.column_stack([ps["seed_p"] * mm, np.degrees(rpy_of(ps["seed_r"]))])
        lines += [" ".join(f"{v:.17g}" for v in row) for row in pose6]
        lines += [" ".join(f"{v:.17g}" for v in row) for row in ps["lengths"] * mm]
        lines += [" ".join(f"{v:.17g}" for v in row) for row in seed6]
        res = subprocess.run([str(exe), str(module), str(work / "out.bin")], input="\n".join(lines) + "\n",
                             capture_output=True, text=True, timeout=600)
        if res.returncode != 0:
            raise RuntimeError(f"genhexkins driver exit {res.returncode}: {res.stderr.strip()[-400:]}")
        say(res.stderr.strip())
        timing = json.loads(res.stdout)
        raw = np.fromfile(work / "out.bin")
        n = N_POSES
        legs = raw[:6 * n].reshape(n, 6) / mm
        fk6 = raw[6 * n:12 * n].reshape(n, 6)
        iters = raw[12 * n:13 * n]
        status = raw[13 * n:14 * n]
        return timing | {"ik_lengths": legs, "fk_p": fk6[:, :3] / mm, "fk_r": rot_of_rpy(np.radians(fk6[:, 3:])),
                         "fk_iterations": iters, "fk_status": status}
    finally:
        shutil.rmtree(work, ignore_errors=True)


def ours(kin: Kinematics, ps: dict[str, np.ndarray]) -> dict[str, Any]:
    from hexapod_ros.core.model.orientation import matrix_to_tt

    p, r, ll = ps["p"], ps["r"], ps["lengths"]
    ph, th, sg = matrix_to_tt(r)
    kin.leg_lengths_tt(p[:10], ph[:10], th[:10], sg[:10])
    big = 100  # the batch calls repeated over a 10^6-pose array, so call overhead does not decide
    pb, phb, thb, sgb, rb = (np.tile(a, (big,) + (1,) * (a.ndim - 1)) for a in (p, ph, th, sg, r))
    t_tt = best_of(lambda: kin.leg_lengths_tt(pb, phb, thb, sgb), 3) / big
    t_rot = best_of(lambda: kin.leg_lengths(pb, rb), 3) / big
    m = 2000
    t_ik_one = best_of(lambda: [kin.leg_lengths_tt(p[k], ph[k], th[k], sg[k]) for k in range(m)], 3) / m
    fk = kin.forward(ll, ps["seed_p"], ps["seed_r"])
    t_fk = best_of(lambda: kin.forward(ll, ps["seed_p"], ps["seed_r"]), 3)
    t_fk_one = best_of(lambda: [kin.forward(ll[k], ps["seed_p"][k], ps["seed_r"][k]) for k in range(m)], 3) / m
    return {"ik_from_tt_batch_poses_per_s": N_POSES / t_tt, "ik_from_rotation_batch_poses_per_s": N_POSES / t_rot,
            "ik_single_pose_us": t_ik_one * 1e6, "fk_batch_solves_per_s": N_POSES / t_fk,
            "fk_single_solve_us": t_fk_one * 1e6, "fk_success_rate": float(fk.success.mean()),
            "fk_iterations_mean": float(fk.iterations[fk.success].mean()), "fk": fk,
            "ik_lengths": kin.leg_lengths_tt(p, ph, th, sg)}


def main() -> int:
    kin = Kinematics(load_geometry(default_geometry_file()))
    ps = poses(kin)
    out: dict[str, Any] = {"poses": N_POSES, "geometry": kin.geometry.name}
    mine = ours(kin, ps)
    out["hexapod_ros"] = {k: v for k, v in mine.items() if k not in ("fk", "ik_lengths")}
    module, origin = find_module()
    out["genhexkins_module"] = origin
    if module is None:
        out["genhexkins"] = {"skipped": origin}
        print(json.dumps(out, indent=2))
        return 0
    gh = run_genhexkins(module, kin, ps)
    ok = gh["fk_status"] == 0
    fk = mine["fk"]
    both = ok & fk.success
    from hexapod_ros.core.model.orientation import rotation_angle_between

    out["genhexkins"] = {
        "ik_poses_per_s": gh["ik_poses_per_s"], "fk_solves_per_s": gh["fk_solves_per_s"],
        "fk_single_solve_us": gh["fk_single_solve_us"], "fk_success_rate": float(ok.mean()),
    }
    out["ratios"] = {
        "ik_from_tt_batch_over_genhexkins": mine["ik_from_tt_batch_poses_per_s"] / gh["ik_poses_per_s"],
        "ik_from_rotation_batch_over_genhexkins": mine["ik_from_rotation_batch_poses_per_s"] / gh["ik_poses_per_s"],
        "fk_batch_over_genhexkins": mine["fk_batch_solves_per_s"] / gh["fk_solves_per_s"],
        "fk_single_us_over_genhexkins": mine["fk_single_solve_us"] / gh["fk_single_solve_us"],
    }
    out["agreement"] = {
        "ik_max_leg_length_difference_mm": float(np.abs(gh["ik_lengths"] - mine["ik_lengths"]).max() * 1e3),
        "fk_both_solved": int(both.sum()),
        "fk_max_position_difference_mm": float(np.linalg.norm(gh["fk_p"][both] - fk.position[both], axis=1).max() * 1e3),
        "fk_max_rotation_difference_deg": float(np.degrees(rotation_angle_between(gh["fk_r"][both],
                                                                                  fk.rotation[both]).max())),
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
