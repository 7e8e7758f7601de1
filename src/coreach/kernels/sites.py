"""Compiled kernel of the loop's forward kinematics (numba, ``cache=True``): the grasp points'
poses and velocities from MuJoCo's kinematics (:meth:`coreach.robots.cell.Cell.ee_state`, at
every control tick).

Conventions of :mod:`coreach.kernels`: plain arrays in, outputs written in place, inputs trusted
(the callers validate). The caller passes the four output arrays: a compiled function that
returns arrays it made has each boxed into a Python object on the way out (a Python-level
call per array), the cost this kernel avoids. The pure-numpy twin (``mj_objectVelocity``'s
arithmetic) is in ``tests/test_kernels_sites.py``; the kernel equals it bit for bit.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["site_states_into"]


@numba.njit(cache=True)
def site_states_into(
    site_xpos: np.ndarray,
    xquat: np.ndarray,
    cvel: np.ndarray,
    subtree_com: np.ndarray,
    index: np.ndarray,
    p: np.ndarray,
    quat: np.ndarray,
    v: np.ndarray,
    w: np.ndarray,
) -> None:
    """Positions (n, 3) [m], orientations (n, 4) (w, x, y, z), velocities (n, 3) [m/s] and
    angular velocities (n, 3) [rad/s] of n sites, world frame, into ``p``, ``quat``, ``v``,
    ``w``, from MuJoCo's kinematics (``mj_kinematics``, ``mj_comPos``, ``mj_comVel``).

    ``index`` (4, n) int64 holds per site ``k``: its id ``index[0, k]``, the body whose
    quaternion is its orientation ``index[1, k]`` (a site without a rotation of its own), its
    body ``index[2, k]`` and that body's subtree root ``index[3, k]``. The velocity is
    ``mj_objectVelocity``'s (world frame): the spatial velocity ``cvel`` [omega; v] of the
    site's body, given at the centre of mass ``c`` of the root's subtree, moved to the site:
    ``v - (p_site - c) x omega``.
    """
    for k in range(index.shape[1]):
        s, f, b, r = index[0, k], index[1, k], index[2, k], index[3, k]
        for c in range(4):
            quat[k, c] = xquat[f, c]
        dx = site_xpos[s, 0] - subtree_com[r, 0]
        dy = site_xpos[s, 1] - subtree_com[r, 1]
        dz = site_xpos[s, 2] - subtree_com[r, 2]
        ox, oy, oz = cvel[b, 0], cvel[b, 1], cvel[b, 2]
        v[k, 0] = cvel[b, 3] - (dy * oz - dz * oy)
        v[k, 1] = cvel[b, 4] - (dz * ox - dx * oz)
        v[k, 2] = cvel[b, 5] - (dx * oy - dy * ox)
        for c in range(3):
            p[k, c] = site_xpos[s, c]
        w[k, 0], w[k, 1], w[k, 2] = ox, oy, oz


def warm_up() -> None:
    """Compile this module's kernel for the argument types the package passes (``MjData``'s
    fields, C float64; int64 indices)."""
    index = np.zeros((4, 2), dtype=np.int64)
    site_states_into(
        np.zeros((3, 3)), np.zeros((3, 4)), np.zeros((3, 6)), np.zeros((3, 3)), index,
        np.empty((2, 3)), np.empty((2, 4)), np.empty((2, 3)), np.empty((2, 3)),
    )
