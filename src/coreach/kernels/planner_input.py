"""Compiled kernel of the planner input's fill (numba, ``cache=True``): an object state's six
fields copied into the object row in one call (``coreach.PlannerInput.set_object``). Not part of
the planner's tick, which :mod:`coreach.kernels.ds` holds.

Each kernel has a pure-numpy twin in ``tests/test_kernels_planner_input.py`` that it equals.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["object_row", "fixed_object_row"]

# Columns of the object row (19), as coreach.kernels.ds.OBJ_*: position, orientation, velocity,
# acceleration, angular velocity and angular acceleration.
_P, _Q, _V, _A, _W, _AL = 0, 3, 7, 10, 13, 16

# object_row's one signature (fixed_object_row): float64 vectors of any layout and alignment,
# read-only (coreach.ObjectState) or fresh (a state the loop propagates) alike; the input's row.
_VECTOR = numba.types.Array(numba.float64, 1, "A", readonly=True, aligned=False)
_OBJECT_ROW_SIGNATURE = (_VECTOR,) * 6 + (numba.types.Array(numba.float64, 1, "C"),)


@numba.njit(cache=True)
def object_row(
    p: np.ndarray, q: np.ndarray, v: np.ndarray, a: np.ndarray, w: np.ndarray, alpha: np.ndarray, row: np.ndarray
) -> bool:
    """An object state's position [m], orientation, velocity [m/s], acceleration [m/s^2],
    angular velocity [rad/s] and angular acceleration [rad/s^2] (float64 vectors of 3, 4, 3, 3,
    3, 3) copied into the object row (19,) (``coreach.PlannerInput.set_object``); False, and
    nothing written, if a length differs."""
    if q.shape[0] != 4 or row.shape[0] != _AL + 3:
        return False
    for vector in (p, v, a, w, alpha):
        if vector.shape[0] != 3:
            return False
    for i in range(3):
        row[_P + i] = p[i]
        row[_V + i] = v[i]
        row[_A + i] = a[i]
        row[_W + i] = w[i]
        row[_AL + i] = alpha[i]
    for i in range(4):
        row[_Q + i] = q[i]
    return True


def fixed_object_row():  # type: ignore[no-untyped-def]
    """:func:`object_row` compiled for its one signature (the cached machine code once there) and
    closed to any other, so that no combination of read-only and fresh float64 vectors compiles a
    second specialisation at run time. Compiled here, at the first call (a planner input's first
    compiled copy, or :func:`warm_up`), not at import."""
    if _OBJECT_ROW_SIGNATURE not in object_row.signatures:
        object_row.compile(_OBJECT_ROW_SIGNATURE)
    object_row.disable_compile()
    return object_row


def warm_up() -> None:
    """Compile this module's kernel for the one signature ``coreach.PlannerInput`` passes."""
    fixed_object_row()
