"""The per-tick run log (``log.csv``): column names, an in-memory recorder and a reader.

One row per control tick, world frame, SI units, quaternions (w, x, y, z). Columns, in order:
``t``, ``gamma``, ``obj_px obj_py obj_pz``, ``obj_qw obj_qx obj_qy obj_qz`` (true object pose),
``vo_px vo_py vo_pz``, then for each arm j = 0, 1, ...: ``arm{j}_ee_px..pz``,
``arm{j}_ee_qw..qz``, ``arm{j}_target_px..pz`` (its real reaching point),
``arm{j}_virtual_px..pz`` (its virtual reaching point), ``arm{j}_q{k}`` and ``arm{j}_qd{k}``
for k = 0..n_joints-1 (joint positions [rad] and speeds [rad/s]).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from coreach.exceptions import ConfigurationError

__all__ = ["log_columns", "RunLog", "read_log"]

Array = NDArray[np.float64]

_XYZ = ("x", "y", "z")
_WXYZ = ("w", "x", "y", "z")


def log_columns(n_arms: int, n_joints: int = 7) -> list[str]:
    """The exact column names of ``log.csv`` for ``n_arms`` arms of ``n_joints`` joints."""
    cols = ["t", "gamma"]
    cols += [f"obj_p{a}" for a in _XYZ] + [f"obj_q{a}" for a in _WXYZ] + [f"vo_p{a}" for a in _XYZ]
    for j in range(n_arms):
        cols += [f"arm{j}_ee_p{a}" for a in _XYZ]
        cols += [f"arm{j}_ee_q{a}" for a in _WXYZ]
        cols += [f"arm{j}_target_p{a}" for a in _XYZ]
        cols += [f"arm{j}_virtual_p{a}" for a in _XYZ]
        cols += [f"arm{j}_q{k}" for k in range(n_joints)]
        cols += [f"arm{j}_qd{k}" for k in range(n_joints)]
    return cols


class RunLog:
    """Pre-allocated, growable table of control ticks.

    Args:
        n_arms: Number of arms.
        n_joints: Joints per arm.
        capacity: Initial number of rows (doubled when full).
    """

    def __init__(self, n_arms: int, n_joints: int = 7, capacity: int = 4096) -> None:
        self.n_arms = int(n_arms)
        self.n_joints = int(n_joints)
        self.columns = log_columns(self.n_arms, self.n_joints)
        self._per_arm = 3 + 4 + 3 + 3 + 2 * self.n_joints
        self._n = 0
        self._allocate(max(capacity, 16))

    def _allocate(self, rows: int) -> None:
        """A table of ``rows`` rows holding the recorded ones, and its per-arm view."""
        data = np.empty((rows, len(self.columns)))
        if self._n:
            data[: self._n] = self._data[: self._n]
        self._data = data
        # Every row's arm columns as (rows, n_arms, per_arm): one row's arm block is one index
        # away, not a slice and a reshape per tick.
        self._arms = data[:, 12:].reshape((rows, self.n_arms, self._per_arm), copy=False)

    def __len__(self) -> int:
        return self._n

    def append(
        self,
        t: float,
        gamma: float,
        p_obj: Array,
        q_obj: Array,
        p_vo: Array,
        p_ee: Array,
        q_ee: Array,
        p_target: Array,
        p_virtual: Array,
        q_joints: Array,
        qd_joints: Array,
    ) -> None:
        """Add one tick; arm arrays are shaped (n_arms, 3 | 4 | n_joints)."""
        self.append_tick(t, gamma, np.concatenate((p_obj, q_obj)), p_vo, (p_ee, q_ee, p_target, p_virtual, q_joints, qd_joints))

    def append_tick(
        self, t: float, gamma: float, object_pose: Array, p_vo: Array, arm_blocks: tuple[Array, ...]
    ) -> None:
        """Add one tick from its blocks as they come (:meth:`next_row` takes a row written at
        once instead).

        Args:
            t: Time [s]. gamma: Eq. 8's gamma.
            object_pose: The object's position [m] and quaternion (w, x, y, z), (7,) (a free
                joint's coordinates).
            p_vo: The virtual object's position (3,) [m].
            arm_blocks: The six per-arm blocks in column order: end-effector positions (n_arms,
                3) [m] and quaternions (n_arms, 4), reaching points and virtual points (n_arms,
                3) [m], joint positions and speeds (n_arms, n_joints) [rad], [rad/s].
        """
        n = self._n
        row = self.next_row()
        row[0] = t
        row[1] = gamma
        row[2:9] = object_pose
        row[9:12] = p_vo
        np.concatenate(arm_blocks, axis=1, out=self._arms[n])

    def next_row(self) -> Array:
        """The next row's buffer (columns,), counted as recorded: the caller writes every column
        of it at once (the simulation's recorder fills it from the world in one compiled pass,
        :func:`coreach.kernels.log_row`)."""
        n = self._n
        if n == self._data.shape[0]:
            self._allocate(2 * n)
        self._n = n + 1
        return self._data[n]

    @property
    def data(self) -> Array:
        """The recorded rows, shape (ticks, columns) (a view)."""
        return self._data[: self._n]

    def column(self, name: str) -> Array:
        """One column by name."""
        return self.data[:, self.columns.index(name)]

    def arm_block(self, prefix: str) -> Array:
        """Columns ``arm{j}_{prefix}...`` stacked as (ticks, n_arms, width), e.g. ``ee_p``."""
        blocks = []
        for j in range(self.n_arms):
            idx = [i for i, c in enumerate(self.columns) if c.startswith(f"arm{j}_{prefix}")]
            if prefix in ("q", "qd"):
                idx = [self.columns.index(f"arm{j}_{prefix}{k}") for k in range(self.n_joints)]
            blocks.append(self.data[:, idx])
        return np.stack(blocks, axis=1)

    def write_csv(self, path: str | Path) -> None:
        """Write the log with a header row; floats at 9 significant digits."""
        np.savetxt(path, self.data, delimiter=",", header=",".join(self.columns), comments="", fmt="%.9g")


def read_log(path: str | Path) -> dict[str, Array]:
    """Read a ``log.csv`` back as {column name: values}.

    Raises:
        ConfigurationError: The file has no header or rows of uneven length.
    """
    path = Path(path)
    with path.open(encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    if not header or header[0] != "t":
        raise ConfigurationError(f"{path}, line 1", ",".join(header), "a log.csv header starting with 't'")
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise ConfigurationError(str(path), str(exc), f"rows of {len(header)} numbers") from exc
    if data.shape[1] != len(header):
        raise ConfigurationError(str(path), data.shape, f"{len(header)} columns")
    return {name: data[:, i] for i, name in enumerate(header)}
