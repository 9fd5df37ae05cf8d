"""`hexapod ik` and `hexapod fk`: one pose or one set of leg lengths, in mm and T&T degrees.

Exit status: 0 done, 1 no solution (fk), 2 bad input.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from hexapod_ros.cli.common import (
    CliError,
    add_common,
    model_of,
    pose_dict_mm_deg,
    report,
    require_finite,
)
from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.model.geometry import LEG_NAMES
from hexapod_ros.core.model.orientation import canonical_tt, tt_to_matrix


def register(sub: Any) -> None:
    ik = sub.add_parser("ik", help="inverse kinematics of one pose (mm, T&T degrees)")
    for name, unit in (("x", "mm"), ("y", "mm"), ("z", "mm"), ("phi", "deg"), ("theta", "deg"), ("sigma", "deg")):
        ik.add_argument(name, type=float, help=f"{name} ({unit})")
    add_common(ik)
    ik.set_defaults(run=run_ik)

    fk = sub.add_parser("fk", help="forward kinematics of six leg lengths (mm)")
    fk.add_argument("lengths", type=float, nargs=6, metavar="L", help="leg lengths leg_1..leg_6 (mm)")
    fk.add_argument("--seed", type=float, nargs=6, metavar=("X", "Y", "Z", "PHI", "THETA", "SIGMA"),
                    help="seed pose (mm, deg); default home")
    add_common(fk)
    fk.set_defaults(run=run_fk)


def run_ik(args: argparse.Namespace) -> int:
    vals = [args.x, args.y, args.z, args.phi, args.theta, args.sigma]
    require_finite(vals, ["X", "Y", "Z", "PHI", "THETA", "SIGMA"])
    model = model_of(args.geometry)
    kin = model.kin
    try:
        phi, theta, sigma = canonical_tt(np.radians(args.phi), np.radians(args.theta), np.radians(args.sigma))
    except RequestError as exc:
        raise CliError(f"THETA={args.theta}: {exc}") from None
    p = np.array([args.x, args.y, args.z]) * 1e-3
    r = tt_to_matrix(phi, theta, sigma)
    ik = kin.inverse(p[None], r[None])
    sm = kin.singularity(p[None], r[None])
    g = kin.geometry
    out = {
        # actuator lengths (what the drives are commanded); with a calibrated geometry they differ
        # from the real joint-centre distances by its actuator_corrections
        "lengths_mm": [float(v) for v in model.command(ik.lengths[0]) * 1e3],
        "real_lengths_mm": [float(v) for v in ik.lengths[0] * 1e3],
        "reachable": bool(ik.reachable[0]),
        # "finite": false when the pose is so far away that its leg lengths overflow (they print as null)
        "finite": bool(np.all(np.isfinite(ik.lengths[0]))),
        "violations": kin.violations(ik),
        "stroke_margin_mm": [float(v) for v in ik.stroke_margin[0] * 1e3],
        "stroke_mm": {"min": [float(v) for v in g.stroke_min * 1e3], "max": [float(v) for v in g.stroke_max * 1e3]},
        "pose": {"x_mm": args.x, "y_mm": args.y, "z_mm": args.z,
                 "phi_deg": float(np.degrees(phi)), "theta_deg": float(np.degrees(theta)),
                 "sigma_deg": float(np.degrees(sigma))},
        "jacobian_det_sign": int(sm.det_sign[0]),
        "min_singular_value": float(sm.min_singular_value[0]),
        "condition_number": float(sm.condition_number[0]),
        "length_scale_mm": float(sm.length_scale * 1e3),
        "geometry": g.name,
    }
    return report(args, out, 0, _print_ik)


def run_fk(args: argparse.Namespace) -> int:
    require_finite(args.lengths, [f"L{i + 1}" for i in range(6)])
    bad = [f"L{i + 1}={v:g}" for i, v in enumerate(args.lengths) if v <= 0]
    if bad:
        raise CliError(f"leg lengths are positive distances in mm; bad: {', '.join(bad)}")
    model = model_of(args.geometry)
    kin = model.kin
    rho = model.real(np.array(args.lengths) * 1e-3)  # actuator -> real lengths
    seed_p = seed_r = None
    if args.seed is not None:
        require_finite(args.seed, ["seed X", "seed Y", "seed Z", "seed PHI", "seed THETA", "seed SIGMA"])
        seed_p = np.array(args.seed[:3]) * 1e-3
        seed_r = tt_to_matrix(*np.radians(args.seed[3:]))
    res = kin.forward(rho, seed_p, seed_r, compiled=False)  # one solve: numpy, no compiler to load
    ok = bool(res.success[0])
    out: dict[str, Any] = {
        "success": ok,
        "pose": pose_dict_mm_deg(res.position[0], res.rotation[0]) if ok else None,
        "iterations": int(res.iterations[0]),
        "residual_mm": float(res.residual[0] * 1e3),
        "status": int(res.status[0]),
        "message": res.message(),
        "geometry": kin.geometry.name,
    }
    return report(args, out, 0 if ok else 1, _print_fk)


def _print_ik(out: dict[str, Any]) -> None:
    p = out["pose"]
    print(f"pose: x {p['x_mm']:.3f} mm, y {p['y_mm']:.3f} mm, z {p['z_mm']:.3f} mm, "
          f"phi {p['phi_deg']:.4f} deg, theta {p['theta_deg']:.4f} deg, sigma {p['sigma_deg']:.4f} deg")
    for name, length, margin in zip(LEG_NAMES, out["lengths_mm"], out["stroke_margin_mm"], strict=False):
        print(f"  {name}: {length:10.4f} mm   (margin to stroke end {margin:9.4f} mm)")
    print(f"reachable: {'yes' if out['reachable'] else 'NO'}")
    for v in out["violations"]:
        print(f"  violated: {v}")
    print(f"Jacobian: det sign {out['jacobian_det_sign']:+d}, smallest singular value {out['min_singular_value']:.4f}, "
          f"condition number {out['condition_number']:.3f} (angular columns / {out['length_scale_mm']:.1f} mm)")


def _print_fk(out: dict[str, Any]) -> None:
    if out["success"]:
        p = out["pose"]
        print(f"pose: x {p['x_mm']:.4f} mm, y {p['y_mm']:.4f} mm, z {p['z_mm']:.4f} mm, "
              f"phi {p['phi_deg']:.5f} deg, theta {p['theta_deg']:.5f} deg, sigma {p['sigma_deg']:.5f} deg")
    else:
        print("no pose: " + out["message"])
    print(f"iterations: {out['iterations']}, residual: {out['residual_mm']:.3g} mm")
