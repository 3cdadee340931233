"""Small dense linear algebra for the control period.

numpy's ``linalg.solve`` costs ~12 us on a 3x3 system here (Python-side dispatch);
solving by cofactors in Python floats costs ~3 us.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def solve3(matrix: NDArray[np.float64], rhs: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Solve ``matrix x = rhs`` for a 3x3 ``matrix`` (or its 9 row-major entries).

    Returns None if the matrix is singular to working precision.
    """
    a, b, c, d, e, f, g, h, i = matrix.ravel().tolist()
    x, y, z = rhs.tolist()
    co_a, co_b, co_c = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * co_a + b * co_b + c * co_c
    scale = max(abs(a), abs(b), abs(c), abs(d), abs(e), abs(f), abs(g), abs(h), abs(i))
    if not abs(det) > 1e-12 * scale**3:  # also catches NaN
        return None
    inv = 1.0 / det
    return np.array(
        [
            (co_a * x + (c * h - b * i) * y + (b * f - c * e) * z) * inv,
            (co_b * x + (a * i - c * g) * y + (c * d - a * f) * z) * inv,
            (co_c * x + (b * g - a * h) * y + (a * e - b * d) * z) * inv,
        ]
    )


def solve_normal(jac: NDArray[np.float64], rhs: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(C^T C)^{-1} rhs`` for a full-column-rank C (8, 3); lstsq if it is singular."""
    solution = solve3(jac.T @ jac, rhs)
    if solution is None:
        return np.linalg.lstsq(jac.T @ jac, rhs, rcond=None)[0].astype(np.float64, copy=False)
    return solution
