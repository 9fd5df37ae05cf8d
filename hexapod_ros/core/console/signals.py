"""The console's data acquisition: named signals kept for a time window, plotted live and exported.

Each signal is a group of columns sampled together (the six leg lengths of one joint state, the
platform pose of one forward-kinematics solution, ...), SI units, time stamped with the source's
stamp (s, the ROS clock). A signal keeps its newest `capacity` samples in a ring of numpy rows, so
appending costs no allocation and a window is one slice.
"""

from __future__ import annotations

import io
import threading
from dataclasses import dataclass

import numpy as np

from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.types import FloatArray

LEGS = [f"leg_{i}" for i in range(1, 7)]


@dataclass(frozen=True)
class SignalSpec:
    """A signal: its columns and their unit (SI), and what it is for the operator."""

    name: str
    columns: tuple[str, ...]
    units: tuple[str, ...]
    label: str


def _legs(unit: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    return tuple(LEGS), (unit,) * 6


SIGNALS: dict[str, SignalSpec] = {s.name: s for s in (
    SignalSpec("leg_lengths", *_legs("m"), "leg lengths (encoders, controller units)"),
    SignalSpec("tracking_error", *_legs("m"), "leg tracking errors, desired minus measured"),
    SignalSpec("motor_force", *_legs("N"), "motor forces"),
    SignalSpec("platform_pose", ("x", "y", "z", "phi", "theta", "sigma"), ("m", "m", "m", "rad", "rad", "rad"),
               "platform pose (FK of the measured legs; T&T angles)"),
    SignalSpec("servo", ("rate", "jitter_p99", "jitter_max"), ("Hz", "s", "s"), "servo rate and period jitter"),
)}


class SignalRing:
    """The newest `capacity` samples of one signal: times (capacity,) s, values (capacity, columns)."""

    def __init__(self, columns: int, capacity: int) -> None:
        self._t = np.zeros(capacity)
        self._v = np.zeros((capacity, columns))
        self._n = 0  # samples ever appended

    def append(self, t: float, values: FloatArray) -> None:
        i = self._n % len(self._t)
        self._t[i] = t
        self._v[i] = values
        self._n += 1

    def window(self, t0: float, t1: float) -> tuple[FloatArray, FloatArray]:
        """Samples with t0 <= t <= t1 in time order: times (K,), values (K, columns)."""
        cap = len(self._t)
        if self._n <= cap:
            t, v = self._t[: self._n], self._v[: self._n]
        else:
            i = self._n % cap
            t, v = np.concatenate([self._t[i:], self._t[:i]]), np.concatenate([self._v[i:], self._v[:i]])
        sel = (t >= t0) & (t <= t1)
        return t[sel].copy(), v[sel].copy()

    def latest(self) -> tuple[float, FloatArray] | None:
        if self._n == 0:
            return None
        i = (self._n - 1) % len(self._t)
        return float(self._t[i]), self._v[i].copy()

    @property
    def count(self) -> int:
        return self._n


class SignalStore:
    """Every signal of SIGNALS, thread-safe (ROS callbacks append, the web server reads).

    capacity: samples kept per signal (at 100 Hz, 60 000 = the last 10 minutes)."""

    def __init__(self, capacity: int = 60_000) -> None:
        if capacity < 2:
            raise RequestError(f"signal capacity must be >= 2 samples, got {capacity}")
        self._rings = {name: SignalRing(len(spec.columns), capacity) for name, spec in SIGNALS.items()}
        self._lock = threading.Lock()

    def append(self, name: str, t: float, values: FloatArray) -> None:
        with self._lock:
            self._rings[name].append(t, values)

    def latest(self, name: str) -> tuple[float, FloatArray] | None:
        with self._lock:
            return self._rings[name].latest()

    def window(self, names: list[str], t0: float, t1: float) -> dict[str, tuple[FloatArray, FloatArray]]:
        check_signals(names)
        if not (np.isfinite(t0) and np.isfinite(t1) and t1 >= t0):
            raise RequestError(f"time window must be finite with end >= start, got [{t0}, {t1}]")
        with self._lock:
            return {n: self._rings[n].window(t0, t1) for n in names}

    def counts(self) -> dict[str, int]:
        with self._lock:
            return {n: r.count for n, r in self._rings.items()}


def check_signals(names: list[str]) -> None:
    if not names:
        raise RequestError(f"signals: choose at least one of {', '.join(SIGNALS)}")
    bad = [n for n in names if n not in SIGNALS]
    if bad:
        raise RequestError(f"signals: unknown {', '.join(repr(b) for b in bad)} (known: {', '.join(SIGNALS)})")


def csv_columns(names: list[str]) -> list[str]:
    """The header of `to_csv`: time_s, then `<signal>.<column>_<unit>` for each chosen signal."""
    return ["time_s"] + [f"{n}.{c}_{u}" for n in names for c, u in zip(SIGNALS[n].columns, SIGNALS[n].units,
                                                                          strict=True)]


def to_csv(data: dict[str, tuple[FloatArray, FloatArray]]) -> str:
    """One table of signal windows, as a spreadsheet or `pandas.read_csv` reads it in one go: a time
    column (s, ROS clock) and one column per quantity, named `<signal>.<column>_<unit>` (SI). Signals keep
    their own stamps (no resampling): one row per distinct stamp, a cell left empty where that signal
    has no sample at that stamp (the driver state's signals share their stamps, so few are)."""
    names = list(data)
    times = np.unique(np.concatenate([data[n][0] for n in names])) if names else np.empty(0)
    width = sum(len(SIGNALS[n].columns) for n in names)
    cells = np.full((times.size, width), np.nan)
    col = 0
    for n in names:
        t, v = data[n]
        k = len(SIGNALS[n].columns)
        if t.size:
            cells[np.searchsorted(times, t), col:col + k] = v
        col += k
    out = io.StringIO()
    out.write(",".join(csv_columns(names)) + "\n")
    for ti, row in zip(times, cells, strict=True):
        out.write(f"{ti:.6f}," + ",".join("" if np.isnan(x) else f"{x:.9g}" for x in row) + "\n")
    return out.getvalue()
