"""The array aliases of the project (numpy arrays; each function's docstring states the shape)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

__all__ = ["BoolArray", "FloatArray", "IntArray"]
