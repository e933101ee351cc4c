"""Comparisons of floating-point results that hold on every CPU.

Use these where two computations may take different BLAS or libm paths: other shapes, other
groupings, other thread counts or another machine. Same-call determinism may stay bit for bit.
"""

from __future__ import annotations

import numpy as np

# BLAS picks kernels and summation orders by shape, thread count and CPU: results then agree to a
# few ulp (measured: at most 2.2e-15 on O(1) weights across OpenBLAS Haswell/Sandybridge/Prescott).
RTOL = 1e-12
ATOL = 1e-13


def assert_close_across_kernels(actual, desired, *, scale: float = 1.0) -> None:
    """``actual`` equals ``desired`` to a few hundred ulp of ``scale`` (the values' magnitude)."""
    np.testing.assert_allclose(actual, desired, rtol=RTOL, atol=ATOL * scale)
