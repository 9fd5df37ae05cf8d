"""Laser tracker measurement model and station registration (pure numpy).

Error model (ISO 10360-10 style, a Leica AT500 / LTD500-class tracker): the maximum permissible
error in distance is a_r + b_r R and transverse to the beam a_t + b_t R (R the range); the typical
error is half the MPE, used here as one standard deviation. The tracker measures a range and two
angles (azimuth, elevation), so the noise is simulated in those coordinates: range sigma
s_r = (a_r + b_r R) / 2, each angle sigma (a_t + b_t R) / (2 R). The resulting error is anisotropic:
an ellipsoid elongated across the beam at long range.

Frames: the tracker frame T is the instrument's own; its pose in the base frame B is the station
(R_BT, p_BT): x_B = R_BT x_T + p_BT. Registration finds the station from the three base nests,
known in B and measured in T, by the best-fit rigid transform (Kabsch / Horn); a nest disturbed since
the base frame was defined shows as a residual, and registration refuses it by name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hexapod_ros.core.errors import ConfigurationError, RegistrationError
from hexapod_ros.core.model.rigid import Rigid, fit_rigid
from hexapod_ros.core.types import BoolArray, FloatArray


@dataclass(frozen=True)
class TrackerErrorModel:
    """MPE coefficients (m, m/m) and the lost-beam probability per measurement.

    Defaults: LTD500 / AT500 class, distance +-(10 um + 0.3 um/m), transverse +-(15 um + 6 um/m)."""

    range_mpe_a: float = 10e-6
    range_mpe_b: float = 0.3e-6
    transverse_mpe_a: float = 15e-6
    transverse_mpe_b: float = 6e-6
    sigma_fraction: float = 0.5  # one sigma = this fraction of the MPE ("typical error is half the MPE")
    lost_beam_probability: float = 0.0
    max_range: float = 40.0  # m

    def __post_init__(self) -> None:
        for name in ("range_mpe_a", "range_mpe_b", "transverse_mpe_a", "transverse_mpe_b", "sigma_fraction",
                     "lost_beam_probability", "max_range"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigurationError(f"tracker error model: {name} must be finite and >= 0, got {v!r}")
        if self.lost_beam_probability > 1:
            raise ConfigurationError(f"lost_beam_probability must be in [0, 1], got {self.lost_beam_probability}")

    def sigmas(self, rng_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(range sigma (N,) m, transverse sigma (N,) m) at ranges (N,) m."""
        r = np.asarray(rng_m, dtype=np.float64)
        k = self.sigma_fraction
        return k * (self.range_mpe_a + self.range_mpe_b * r), k * (self.transverse_mpe_a + self.transverse_mpe_b * r)

    def covariance(self, points_t: FloatArray) -> FloatArray:
        """Covariance (N, 3, 3) of measured points (N, 3) in the tracker frame: range sigma along
        the beam, transverse sigma in the two directions across it."""
        p = np.asarray(points_t, dtype=np.float64).reshape(-1, 3)
        r = np.linalg.norm(p, axis=1)
        sr, st = self.sigmas(r)
        u = p / np.where(r > 0, r, 1.0)[:, None]
        along = np.einsum("ni,nj->nij", u, u)
        return np.asarray(sr[:, None, None] ** 2 * along + st[:, None, None] ** 2 * (np.eye(3) - along))


def measure(points_b: FloatArray, station: Rigid, model: TrackerErrorModel, rng: np.random.Generator
            ) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Simulated measurement of true points (N, 3) in the base frame from a station.

    Returns (measured points in the tracker frame (N, 3), their covariance (N, 3, 3) in the tracker
    frame, lost (N,) True where the beam was lost: those points are NaN)."""
    pt = station.apply_inverse(np.asarray(points_b, dtype=np.float64).reshape(-1, 3))
    r = np.linalg.norm(pt, axis=1)
    az = np.arctan2(pt[:, 1], pt[:, 0])
    el = np.arcsin(np.clip(pt[:, 2] / np.where(r > 0, r, 1.0), -1.0, 1.0))
    sr, st = model.sigmas(r)
    rn = r + rng.normal(0.0, 1.0, r.size) * sr
    azn = az + rng.normal(0.0, 1.0, r.size) * st / np.maximum(r * np.cos(el), 1e-9)
    eln = el + rng.normal(0.0, 1.0, r.size) * st / np.maximum(r, 1e-9)
    out = np.stack([rn * np.cos(eln) * np.cos(azn), rn * np.cos(eln) * np.sin(azn), rn * np.sin(eln)], axis=1)
    lost = (rng.random(r.size) < model.lost_beam_probability) | (r > model.max_range)
    out[lost] = np.nan
    return out, model.covariance(out if not np.any(lost) else np.where(lost[:, None], pt, out)), lost



@dataclass(frozen=True)
class Registration:
    station: Rigid
    residuals: FloatArray  # (K,) m, |R x_T + p - x_B| per nest
    rms: float


def register_station(nests_t: FloatArray, nests_b: FloatArray, names: list[str], tolerance: float) -> Registration:
    """Register the tracker station from the base nests measured (K, 3) in the tracker frame and
    known (K, 3) in the base frame. Refuses (RegistrationError) when fewer than 3 nests, when the
    nests are nearly collinear, or when any nest's residual exceeds `tolerance` (m): a nest moved
    since the base frame was defined, or the wrong nest was measured."""
    mt = np.asarray(nests_t, dtype=np.float64).reshape(-1, 3)
    mb = np.asarray(nests_b, dtype=np.float64).reshape(-1, 3)
    if mt.shape != mb.shape or mt.shape[0] < 3 or len(names) != mt.shape[0]:
        raise RegistrationError(f"registration needs at least 3 nests measured and known by name; got {mt.shape[0]} "
                                f"measured for {len(names)} names")
    if not (np.all(np.isfinite(mt)) and np.all(np.isfinite(mb))):
        bad = [names[i] for i in range(len(names)) if not np.all(np.isfinite(mt[i]))]
        raise RegistrationError(f"registration: nests {bad} have no valid measurement (lost beam?)")
    spread = np.linalg.svd(mb - mb.mean(axis=0), compute_uv=False)
    if spread[1] < 0.05:
        raise RegistrationError(f"registration: the nests are nearly collinear (second spread {spread[1] * 1e3:.1f} mm); "
                                "the station rotation is not determined")
    st = fit_rigid(mt, mb)  # tracker frame -> base frame
    res = np.linalg.norm(st.apply(mt) - mb, axis=1)
    if np.any(res > tolerance):
        # with three nests a single disturbed one spreads its error over all; name the worst and show all
        order = np.argsort(-res)
        detail = ", ".join(f"{names[i]} {res[i] * 1e3:.3f} mm" for i in order)
        raise RegistrationError(f"registration refused: nest residuals {detail} exceed {tolerance * 1e3:.3f} mm; "
                                f"a nest was disturbed or mismeasured (largest: {names[order[0]]})")
    return Registration(st, res, float(np.sqrt(np.mean(res**2))))
