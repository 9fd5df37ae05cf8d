"""A simulated campaign's results against the machine that was simulated: the recovered joint
centres along and across each leg, with their reported uncertainty, and the actuator errors.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hexapod_ros.core.calibration.reflectors import ReflectorFrame
from hexapod_ros.core.calibration.result import ModelResult
from hexapod_ros.core.metrology.targets import DEFAULT_LAYOUT
from hexapod_ros.core.model.as_built import AsBuiltCell
from hexapod_ros.core.model.rigid import fit_rigid
from hexapod_ros.core.types import FloatArray


def _along_across(err: FloatArray, axis: FloatArray) -> tuple[float, float]:
    al = float(err @ axis)
    return al, float(np.linalg.norm(err - al * axis))


def truth_comparison(frame: ReflectorFrame, models: dict[str, ModelResult], cell: AsBuiltCell) -> dict[str, Any]:
    """Recovered joint centres against the simulator's truth, along and across each leg (at home),
    with the reported uncertainty: the largest |error| / sigma over the covariance's principal axes."""
    t_fp = fit_rigid(DEFAULT_LAYOUT.reflectors, frame.reference)  # true platform -> F
    home = cell.true.level_assembly
    legs = cell.true.platform_joints + home - cell.true.base_joints
    u_nest = legs / np.linalg.norm(legs, axis=1, keepdims=True)
    u_f = (t_fp.rotation @ u_nest.T).T
    res: dict[str, Any] = {"as_built": cell.source}
    for method, r in models.items():
        rows = []
        for kind, est, true, axes, covs, rot in (
                ("A", r.a_nest, cell.true.base_joints, u_nest, r.base_cov, r.t_b.rotation),
                ("B", r.b_f, t_fp.apply(cell.true.platform_joints), u_f, r.platform_cov, r.t_p.rotation)):
            for i in range(6):
                e = est[i] - true[i]
                al, ac = _along_across(e, axes[i])
                cov = rot.T @ covs[i] @ rot  # back into the frame of `est`
                w, v = np.linalg.eigh(cov)
                z = np.abs(v.T @ e) / np.sqrt(np.maximum(w, 1e-30))
                rows.append({"joint": f"{kind}{i + 1}", "error_mm": (e * 1e3).tolist(), "along_leg_mm": al * 1e3,
                             "across_leg_mm": ac * 1e3,
                             "sigma_along_mm": float(np.sqrt(max(axes[i] @ cov @ axes[i], 0.0)) * 1e3),
                             "max_sigma_ratio": float(z.max())})
        true_act = cell.actuator_errors
        res[method] = {"joints": rows,
                       "across_leg_max_mm": max(x["across_leg_mm"] for x in rows),
                       "along_leg_max_mm": max(abs(x["along_leg_mm"]) for x in rows),
                       "all_within_3_sigma": all(x["max_sigma_ratio"] <= 3.0 for x in rows),
                       "offset_error_mm": ((r.model.actuators.offset - true_act.offset) * 1e3).tolist(),
                       "gain_error_ppm": ((r.model.actuators.gain - true_act.gain) * 1e6).tolist()}
    return res
