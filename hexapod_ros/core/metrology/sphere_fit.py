"""Sphere fits of joint centres from tracker points (paper §3.1, eq. 2, "through an optimization").

A tooling ball fixed on a leg's lower body moves on a sphere centred at the base joint A_i; one on
the upper rod moves, in the platform frame, on a sphere centred at the platform joint B_i. Four
non-coplanar points fix a sphere (the paper's determinant, eq. 2); with more, the fit is:

1. algebraic: |x|^2 = 2 c.x + d is linear in (c, d) (the least-squares form of eq. 2): a start
   that needs no guess;
2. geometric: Gauss-Newton on the orthogonal distances |x_k - c| - r, each weighted by the
   tracker's variance along the radial direction (u_k^T Sigma_k u_k) when covariances are given.

The centre's covariance is (J^T W J)^-1 on the geometric fit, inflated by the a-posteriori variance
factor when the residuals are larger than the stated noise (never deflated). A small cap is
ill-conditioned along its axis: the fit reports the cap's half-angle, the centre's standard
deviation along the cap axis and across it, and a warning when the axial one is large.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hexapod_ros.core.errors import SphereFitError
from hexapod_ros.core.types import FloatArray

#: warn when the centre's standard deviation along the cap axis exceeds this (m): the length
#: offsets absorb much of it, but a joint this uncertain needs a wider sweep
AXIAL_SIGMA_WARNING = 0.5e-3
#: warn when the cap's half-angle is below this (rad)
CAP_WARNING = np.radians(10.0)



@dataclass(frozen=True)
class SphereFit:
    centre: FloatArray  # (3,) m
    radius: float  # m
    rms: float  # m, RMS orthogonal residual
    covariance: FloatArray  # (3, 3) m^2, the centre's
    cap_axis: FloatArray  # (3,) unit vector from the centre to the points' mean direction
    cap_half_angle: float  # rad, the largest angle of a point from the cap axis
    sigma_axial: float  # m, the centre's standard deviation along the cap axis
    sigma_transverse: float  # m, the largest standard deviation across it
    points: int
    iterations: int
    warning: str = ""

    def to_report(self) -> dict[str, object]:
        """Human-edge summary (mm, degrees)."""
        return {"centre_mm": (self.centre * 1e3).tolist(), "radius_mm": self.radius * 1e3, "rms_mm": self.rms * 1e3,
                "sigma_axial_mm": self.sigma_axial * 1e3, "sigma_transverse_mm": self.sigma_transverse * 1e3,
                "cap_half_angle_deg": float(np.degrees(self.cap_half_angle)), "points": self.points,
                "warning": self.warning}


def _check_points(points: FloatArray, what: str) -> FloatArray:
    x = np.asarray(points, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise SphereFitError(f"{what}: points must have shape (N, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        bad = np.flatnonzero(~np.all(np.isfinite(x), axis=1)).tolist()
        raise SphereFitError(f"{what}: points {bad} are not finite")
    if x.shape[0] < 4:
        raise SphereFitError(f"{what}: a sphere needs at least 4 points, got {x.shape[0]}")
    spread = np.linalg.svd(x - x.mean(axis=0), compute_uv=False)
    if spread[2] <= 1e-9 * max(spread[0], 1e-12) or spread[2] < 1e-9:
        raise SphereFitError(f"{what}: the {x.shape[0]} points are coplanar (out-of-plane spread "
                             f"{spread[2] / np.sqrt(x.shape[0]) * 1e3:.2e} mm): no unique sphere")
    return x


def algebraic_sphere(points: FloatArray, what: str = "sphere") -> tuple[FloatArray, float]:
    """Least-squares solution of |x|^2 = 2 c.x + d (eq. 2 for N >= 4 points): centre (3,), radius."""
    x = _check_points(points, what)
    shift = x.mean(axis=0)
    y = x - shift  # conditioning: centred coordinates
    a = np.column_stack([2.0 * y, np.ones(len(y))])
    b = np.einsum("ij,ij->i", y, y)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    c = sol[:3]
    r2 = sol[3] + c @ c
    if not r2 > 0:
        raise SphereFitError(f"{what}: the algebraic fit has no real radius (r^2 = {r2:.3e} m^2)")
    return c + shift, float(np.sqrt(r2))


def _orthogonal(x: FloatArray, c: FloatArray, r: float, cov: FloatArray | None
                ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Orthogonal residuals |x - c| - r (N,), their Jacobian in (c, r) (N, 4), weights (N,) (the
    inverse radial variance, or ones), unit radial directions (N, 3)."""
    d = x - c
    u = d / np.linalg.norm(d, axis=1)[:, None]
    res = np.linalg.norm(d, axis=1) - r
    w = np.ones(len(x)) if cov is None else 1.0 / np.einsum("ni,nij,nj->n", u, cov, u)
    return res, np.column_stack([-u, -np.ones(len(x))]), w, u


def fit_sphere(points: FloatArray, covariances: FloatArray | None = None, what: str = "sphere",
               max_iterations: int = 50, tolerance: float = 1e-12) -> SphereFit:
    """Geometric sphere fit of points (N, 3), m, optionally with per-point covariances (N, 3, 3), m^2.

    Raises SphereFitError for fewer than 4 points, non-finite or coplanar points."""
    x = _check_points(points, what)
    n = x.shape[0]
    cov = None if covariances is None else np.asarray(covariances, dtype=np.float64).reshape(n, 3, 3)
    c, r = algebraic_sphere(x, what)
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 (the count is reported)
        res, jac, w, _ = _orthogonal(x, c, r, cov)
        jw = jac * w[:, None]
        step = np.linalg.solve(jac.T @ jw, -(jw.T @ res))
        c, r = c + step[:3], r + step[3]
        if np.max(np.abs(step)) < tolerance:
            break
    res, jac, w, u = _orthogonal(x, c, r, cov)
    normal = jac.T @ (jac * w[:, None])
    dof = n - 4
    chi2 = float(np.sum(w * res**2))
    if cov is None:  # unit weights: the a-posteriori variance is the only noise estimate
        factor = chi2 / dof if dof > 0 else np.nan  # four points: an exact sphere, no noise estimate
    else:  # stated noise, inflated when the residuals say it is larger
        factor = max(1.0, chi2 / dof) if dof > 0 else 1.0
    try:
        full = np.linalg.inv(normal) * factor
    except np.linalg.LinAlgError:
        raise SphereFitError(f"{what}: the geometric fit is singular (points on a circle?)") from None
    ccov = full[:3, :3]
    axis = u.mean(axis=0)
    axis /= np.linalg.norm(axis)
    half = float(np.max(np.arccos(np.clip(u @ axis, -1.0, 1.0))))
    warning = ""
    if np.all(np.isfinite(ccov)):
        s_ax = float(np.sqrt(max(axis @ ccov @ axis, 0.0)))
        proj = np.eye(3) - np.outer(axis, axis)
        s_tr = float(np.sqrt(max(np.linalg.eigvalsh(proj @ ccov @ proj).max(), 0.0)))
    else:
        s_ax = s_tr = float("nan")
        warning = "4 points and no stated noise: the sphere is exact, its uncertainty unknown; "
    if half < CAP_WARNING or s_ax > AXIAL_SIGMA_WARNING:
        warning += (f"small cap: half-angle {np.degrees(half):.1f} deg, centre uncertain by {s_ax * 1e3:.3f} mm (1 sigma) "
                   "along the cap axis; sweep the joint further")
    return SphereFit(centre=c, radius=float(r), rms=float(np.sqrt(np.mean(res**2))), covariance=ccov, cap_axis=axis,
                     cap_half_angle=half, sigma_axial=s_ax, sigma_transverse=s_tr, points=n, iterations=it,
                     warning=warning)
