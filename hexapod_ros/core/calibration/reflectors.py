"""The platform frame F of the three reflectors (the paper's R_P) and the platform pose at every
measured pose (step 1 of the calibration, shared by every method and by the validation).

The reflectors' coordinates in F are the generalised-Procrustes mean over all poses where the three
were measured; each pose's transform F -> base is the Kabsch fit of those coordinates to the
measured reflectors. Poses are keyed by `PoseData.key` (step, index).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hexapod_ros.core.calibration.data import ACCURACY_CHECK, CampaignData, PoseData, PoseKey
from hexapod_ros.core.errors import CalibrationError
from hexapod_ros.core.metrology.targets import REFLECTORS
from hexapod_ros.core.model.rigid import Rigid, fit_rigid_batch
from hexapod_ros.core.types import FloatArray


@dataclass
class ReflectorFrame:
    reference: FloatArray  # (J, 3) reflector coordinates in F, m
    poses: dict[PoseKey, Rigid]  # PoseData.key -> F -> base (nest frame)
    rms: float  # m, RMS reflector residual of the per-pose fits

    def measured(self, poses: list[PoseData]) -> list[PoseData]:
        """The poses (in their order) whose platform pose this frame holds."""
        return [p for p in poses if p.key in self.poses]

    def pose(self, p: PoseData) -> Rigid:
        """F -> base (nest frame) at pose p."""
        return self.poses[p.key]


def reflector_frame(poses: list[PoseData], names: list[str] = REFLECTORS, iterations: int = 4) -> ReflectorFrame:
    """The platform frame F of the reflectors and each pose's F -> base transform (step 1)."""
    use = [p for p in poses if p.has(names)]
    if not use:
        raise CalibrationError(f"no pose has all of {names} measured: the platform pose is unknown")
    meas = np.array([[p.points[n] for n in names] for p in use])  # (N, J, 3)
    first = meas[0]
    c = first.mean(axis=0)
    x = first[0] - c
    _, _, vt = np.linalg.svd(first - c)
    z = vt[2] if vt[2][2] >= 0 else -vt[2]
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    frame0 = np.array([x, np.cross(z, x), z])  # rows: F axes in base
    ref = (first - c) @ frame0.T
    for _ in range(iterations):
        rot, tr = fit_rigid_batch(ref, meas)
        local = np.einsum("nji,nkj->nki", rot, meas - tr[:, None, :])  # R^T (x - t)
        ref = local.mean(axis=0)
        ref -= ref.mean(axis=0)
    rot, tr = fit_rigid_batch(ref, meas)
    pred = np.einsum("nij,kj->nki", rot, ref) + tr[:, None, :]
    rms = float(np.sqrt(np.mean(np.sum((pred - meas) ** 2, axis=2))))
    return ReflectorFrame(ref, {p.key: Rigid(rot[k], tr[k]) for k, p in enumerate(use)}, rms)


def validation_frame(data: CampaignData, reference: FloatArray) -> ReflectorFrame:
    """F -> base transforms of the validation poses, with the identification's reflector coordinates."""
    val = [p for p in data.of_step(ACCURACY_CHECK) if p.has(REFLECTORS)]
    if not val:
        return ReflectorFrame(reference, {}, float("nan"))
    meas = np.array([[p.points[n] for n in REFLECTORS] for p in val])
    rot, tr = fit_rigid_batch(reference, meas)
    pred = np.einsum("nij,kj->nki", rot, reference) + tr[:, None, :]
    rms = float(np.sqrt(np.mean(np.sum((pred - meas) ** 2, axis=2))))
    return ReflectorFrame(reference, {p.key: Rigid(rot[k], tr[k]) for k, p in enumerate(val)}, rms)
