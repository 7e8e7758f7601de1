"""Views of the ``MjData`` fields a cell reads and writes at every control tick.

An ``MjData`` keeps its buffers for its whole life, but each field access (``data.qpos``) makes
a new array object; a :class:`~coreach.robots.cell.Cell` keeps these views for the last
``MjData`` it was given (:meth:`DataViews.of`) instead of making them at every tick.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = ["DataViews", "row_view"]

Array = NDArray[np.float64]


def row_view(field: Array, adr: NDArray[np.int64]) -> Array | None:
    """``field[adr]`` for addresses ``adr`` (n_rows, n) as a view (n_rows, n) of ``field`` if
    every row is a run of consecutive addresses and the rows start at one spacing (MuJoCo
    numbers a chain's joints in order), else None."""
    n_rows, n = adr.shape
    start = int(adr[0, 0])
    spacing = int(adr[1, 0]) - start if n_rows > 1 else n
    expected = start + spacing * np.arange(n_rows)[:, None] + np.arange(n)[None, :]
    end = start + spacing * n_rows
    if spacing < n or not np.array_equal(adr, expected) or end > field.shape[0]:
        return None
    return field[start:end].reshape(n_rows, spacing)[:, :n]


class DataViews(NamedTuple):
    """The fields of one ``MjData`` a cell reads or writes every tick, and the arms' joint rows
    as views (n_arms, n_joints) of ``qpos``, ``qvel`` and ``qfrc_applied`` (None where the
    addresses are not equally spaced runs: :func:`row_view`)."""

    qpos: Array
    ctrl: Array
    qfrc_applied: Array
    site_xpos: Array
    xquat: Array
    cvel: Array
    subtree_com: Array
    q_rows: Array | None
    qd_rows: Array | None
    qfrc_rows: Array | None

    @classmethod
    def of(cls, data: mujoco.MjData, qpos_adr: NDArray[np.int64], dof_adr: NDArray[np.int64]) -> DataViews:
        """The views of ``data``, with the joint rows at ``qpos_adr`` and ``dof_adr`` (n_arms,
        n_joints)."""
        return cls(
            data.qpos, data.ctrl, data.qfrc_applied, data.site_xpos, data.xquat, data.cvel, data.subtree_com,
            row_view(data.qpos, qpos_adr), row_view(data.qvel, dof_adr), row_view(data.qfrc_applied, dof_adr),
        )
