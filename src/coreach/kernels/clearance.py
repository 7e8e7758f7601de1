r"""Compiled kernel of the IK's clearance limit (numba, ``cache=True``): the collision rows of all
geom pairs in range, Jacobians included (:class:`coreach.robots.ik.limits.ClearanceLimit`).

Per pair MuJoCo measures the distance and the witness points (``mj_geomDistance``, its public
API, called by the limit: the geometry is MuJoCo's). The rest of a pair's work is here, for all
pairs in one call: the translational Jacobian of each witness point on its body, and the row.

The Jacobian of a point ``p`` on a body is, per dof ``i`` of the body's kinematic chain (the
body's dofs, then their parents' by ``dof_parentid``, to the world),

.. math::

    J_{:, i} = v_i + \omega_i \times (p - c),

with ``(omega_i, v_i)`` the dof's motion axis ``cdof[i]`` (MjData: com-based, rotation first)
and ``c`` the centre of mass of the subtree of the body's root (``subtree_com``); the columns of
the other dofs are zero. That is the meaning of ``cdof`` MuJoCo documents, and it is what
``mj_jac`` returns for the same data to the last bit (``tests/test_kernels_clearance.py``
compares them), so the rows equal those built from ``mj_jac`` exactly.

Conventions of :mod:`coreach.kernels`: plain arrays in, outputs written in place, inputs
trusted (the callers validate). The reference twin, in ``tests/test_kernels_clearance.py``, is
numpy with MuJoCo's ``mj_jac``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["point_jacobian", "clearance_jacobian_rows"]


@numba.njit(cache=True)
def point_jacobian(
    cdof: np.ndarray,
    subtree_com: np.ndarray,
    body_rootid: np.ndarray,
    body_dofadr: np.ndarray,
    body_dofnum: np.ndarray,
    body_parentid: np.ndarray,
    dof_parentid: np.ndarray,
    body: int,
    point: np.ndarray,
    out: np.ndarray,
) -> None:
    """The translational Jacobian (3, nv) of the world point ``point`` (3,) [m] fixed to body
    ``body`` into ``out`` (see the module): motion axes ``cdof`` (nv, 6), subtree centres of mass
    ``subtree_com`` (nbody, 3) [m], and the model's tree (``body_rootid``, ``body_dofadr``,
    ``body_dofnum``, ``body_parentid``, ``dof_parentid``)."""
    out[:] = 0.0
    root = body_rootid[body]
    ox = point[0] - subtree_com[root, 0]
    oy = point[1] - subtree_com[root, 1]
    oz = point[2] - subtree_com[root, 2]
    # A body welded to its parent moves as the parent does.
    while body > 0 and body_dofnum[body] == 0:
        body = body_parentid[body]
    if body == 0:
        return
    i = body_dofadr[body] + body_dofnum[body] - 1
    while i >= 0:
        w0, w1, w2 = cdof[i, 0], cdof[i, 1], cdof[i, 2]
        out[0, i] = cdof[i, 3] + (w1 * oz - w2 * oy)
        out[1, i] = cdof[i, 4] + (w2 * ox - w0 * oz)
        out[2, i] = cdof[i, 5] + (w0 * oy - w1 * ox)
        i = dof_parentid[i]


@numba.njit(cache=True)
def clearance_jacobian_rows(
    fromto: np.ndarray,
    dist: np.ndarray,
    bodies: np.ndarray,
    cdof: np.ndarray,
    subtree_com: np.ndarray,
    body_rootid: np.ndarray,
    body_dofadr: np.ndarray,
    body_dofnum: np.ndarray,
    body_parentid: np.ndarray,
    dof_parentid: np.ndarray,
    gain: float,
    minimum_distance: float,
    floor: float,
    jac: np.ndarray,
    G: np.ndarray,
    h: np.ndarray,
) -> None:
    """The rows ``G dq <= h`` of ``m = G.shape[0]`` geom pairs (``ClearanceLimit``).

    Pair ``k``: witness segment ``fromto[k]`` (p_1 on the first geom, p_2 on the second) [m],
    distance ``dist[k]`` [m], the bodies ``bodies[k]`` (2,) of its geoms. The row is
    ``-n^T (J_2(p_2) - J_1(p_1))`` with the unit normal ``n`` from p_1 to p_2 (the x axis for
    coincident points), its sign turned for a penetrating pair; the bound
    ``max(gain (d - d_min), floor)``, ``floor`` for a penetrating pair. ``jac`` (2, 3, nv) is
    work space for the two point Jacobians (:func:`point_jacobian`).
    """
    nv = G.shape[1]
    j1, j2 = jac[0], jac[1]
    for k in range(G.shape[0]):
        point_jacobian(
            cdof, subtree_com, body_rootid, body_dofadr, body_dofnum, body_parentid,
            dof_parentid, bodies[k, 0], fromto[k, :3], j1,
        )
        point_jacobian(
            cdof, subtree_com, body_rootid, body_dofadr, body_dofnum, body_parentid,
            dof_parentid, bodies[k, 1], fromto[k, 3:], j2,
        )
        nx, ny, nz = fromto[k, 3] - fromto[k, 0], fromto[k, 4] - fromto[k, 1], fromto[k, 5] - fromto[k, 2]
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        if norm < 1e-15:
            nx, ny, nz, norm = 1.0, 0.0, 0.0, 1.0
        d = dist[k]
        s = (-1.0 if d >= 0.0 else 1.0) / norm
        nx, ny, nz = nx * s, ny * s, nz * s
        for c in range(nv):
            G[k, c] = (
                nx * (j2[0, c] - j1[0, c])
                + ny * (j2[1, c] - j1[1, c])
                + nz * (j2[2, c] - j1[2, c])
            )
        h[k] = max(gain * (d - minimum_distance), floor) if d >= 0.0 else floor


def warm_up() -> None:
    """Compile this module's kernels for the argument types the package passes (written to the
    cache)."""
    nv, nbody = 4, 3
    # MuJoCo's index arrays are int32.
    tree = np.array([0, 0, 1], dtype=np.int32)
    dofs = np.array([0, 0, 1], dtype=np.int32)
    dof_parent = np.array([-1, 0, 1, 2], dtype=np.int32)
    bodies = np.array([[1, 2]], dtype=np.int64)
    clearance_jacobian_rows(
        np.zeros((2, 6)), np.ones(2), bodies, np.zeros((nv, 6)), np.zeros((nbody, 3)), tree * 0 + 1,
        dofs, dofs + 1, tree, dof_parent, 0.5, 0.04, 0.0, np.empty((2, 3, nv)), np.empty((1, nv)),
        np.empty(1),
    )
