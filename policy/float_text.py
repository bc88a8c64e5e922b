"""Vectorised float <-> text conversion that matches Python's `repr(float)` exactly.

The FACT files were written by Python's csv module, so every float is its
shortest round-trip `repr`. Formatting 5 million values one by one in Python
takes seconds on the lab machines; Arrow's C++ formatter agrees with `repr`
for ordinary magnitudes, and the few cells where the two styles differ
(integral values, |x| < 1e-4, |x| >= 1e13, NaN/inf) are formatted by `repr`.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

# Outside this band Arrow switches to or from exponent notation at different
# points than Python does.
_ARROW_SAFE_MIN = 1e-4
_ARROW_SAFE_MAX = 1e7


def format_floats(values: np.ndarray) -> pa.StringArray:
    """Return `[repr(float(v)) for v in values]` as an Arrow string array, fast."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    text = pc.cast(pa.array(values), pa.string())
    magnitude = np.abs(values)
    ordinary = (magnitude >= _ARROW_SAFE_MIN) & (magnitude < _ARROW_SAFE_MAX)
    with np.errstate(invalid="ignore"):
        integral = (values == np.trunc(values)) & (magnitude < _ARROW_SAFE_MAX)
    if integral.any():
        # Arrow writes 3.0 as "3" and -0.0 as "-0"; repr adds ".0".
        text = pc.if_else(pa.array(integral), pc.binary_join_element_wise(text, ".0", ""), text)
    odd = ~(ordinary | integral)
    if odd.any():
        replacements = pa.array([repr(v) for v in values[odd].tolist()], pa.string())
        text = pc.replace_with_mask(text, pa.array(odd), replacements)
    return text


def format_ints(values: np.ndarray) -> pa.StringArray:
    return pc.cast(pa.array(np.asarray(values, dtype=np.int64)), pa.string())
