"""The design model A(q⁻¹), B(q⁻¹) as the GPC design and its loop analysis read it, and the design error."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from codegen.base.errors import CodegenError

__all__ = ["EPS", "DesignError", "checked_model"]

# Machine epsilon of float64, the unit of the design's rounding-noise thresholds.
EPS = float(np.finfo(float).eps)


class DesignError(CodegenError):
    """The model or the horizons admit no GPC design, or the design is unstable."""


def checked_model(A: Sequence[float], B: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) as float arrays, checked: A monic, B not all zero, every coefficient finite.

    Raises
    ------
    DesignError
        Naming ``model.A`` or ``model.B``.
    """
    A = np.asarray(A, dtype=float).ravel()
    B = np.asarray(B, dtype=float).ravel()
    if A.size < 1 or A[0] != 1.0:
        raise DesignError(f"A must be monic (A[0] = 1), got {A.tolist()!r}", field="model.A")
    if B.size < 1 or not np.any(B != 0.0):
        raise DesignError(f"B must have a non-zero coefficient, got {B.tolist()!r}", field="model.B")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise DesignError("A and B must hold finite numbers", field="model.A")
    return A, B
