"""JSON as every reader takes it: non-finite numbers become null (Python's json writes Infinity and
NaN, which are not JSON); the fields around them say what a missing number means."""

from __future__ import annotations

import json
import math
from typing import Any


def json_safe(obj: Any) -> Any:
    """`obj` with every non-finite float (also numpy's) as None, tuples as lists."""
    if isinstance(obj, float):  # numpy.float64 is a float
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def dumps(obj: Any, **kwargs: Any) -> str:
    """json.dumps of json_safe(obj); refuses (ValueError) rather than write a non-JSON number.

    Most objects hold no non-finite number: they are written as they are (a third of the time of the
    copy json_safe makes), and copied only when json refuses them."""
    try:
        return json.dumps(obj, allow_nan=False, **kwargs)
    except ValueError:
        return json.dumps(json_safe(obj), allow_nan=False, **kwargs)
