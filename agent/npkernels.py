"""numpy's C kernels without their Python wrappers, for the planner's many small calls.

Each wrapper spends a few microseconds on argument handling per call, more than the
kernel itself on the handful of points a plan's inner steps see. Both loaders fall back to
the public function (the same bits) should numpy move the kernel; tests/agent/
test_perf_perception2.py checks them bit for bit against the public functions.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["batched_solve", "c_einsum"]


def _load_c_einsum() -> Callable[..., np.ndarray]:
    """The C kernel of ``np.einsum`` (what np.einsum itself calls when not optimizing)."""
    try:
        from numpy._core.multiarray import c_einsum as kernel
    except ImportError:
        return np.einsum
    return kernel


def _load_batched_solve() -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The LAPACK kernel behind ``np.linalg.solve`` (same gesv, same bits), called directly.

    The public wrapper spends three times the solve itself on type and shape checks of a
    handful of 3x3 systems; callers must pass systems that cannot be singular (its error
    would not be raised here).
    """
    try:
        from numpy.linalg import _umath_linalg
        gufunc = _umath_linalg.solve
    except (ImportError, AttributeError):
        return np.linalg.solve

    def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return gufunc(a, b, signature="dd->d")

    return solve


#: np.einsum without its Python wrapper
c_einsum = _load_c_einsum()
#: np.linalg.solve without its Python wrapper, for batches of non-singular float64 systems
batched_solve = _load_batched_solve()
