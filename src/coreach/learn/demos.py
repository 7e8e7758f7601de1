"""Demonstrations: trajectories towards one attractor, validated, and their file formats.

A demonstration set is one or several trajectories, each sampled at increasing times, in any
spatial dimension ``d`` (2 for LASA, 3 for the virtual object). Velocities are taken from the file
when given, otherwise estimated by finite differences (second order, ``numpy.gradient``).

File formats read by :func:`load_demonstrations`:

* CSV, with a header row. Columns: ``demo`` (integer trajectory id), ``t`` (time [s]), the
  positions ``x, y`` or ``x, y, z``, and optionally the velocities ``vx, vy`` or ``vx, vy, vz``.
  Rows of one trajectory are contiguous or not; they are sorted by ``t`` within each ``demo``.
* NPZ (``numpy.savez``; read with ``allow_pickle=False``), either
  ``positions`` (n_demos, n_samples, d), ``times`` (n_samples,) or (n_demos, n_samples), optional
  ``velocities`` like ``positions``; or flat arrays ``positions`` (N, d), ``times`` (N,),
  ``demo`` (N,) integer ids, optional ``velocities`` (N, d).
"""

from __future__ import annotations

import csv
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array
from coreach.exceptions import ConfigurationError, InvalidInputError, ShapeError

__all__ = ["Trajectory", "Demonstrations", "load_demonstrations", "save_demonstrations"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]

_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class Trajectory:
    """One demonstration, validated on construction.

    Attributes:
        times: Sample times [s], shape (N,), strictly increasing, N >= 2.
        positions: Positions [any length unit], shape (N, d).
        velocities: Velocities [length unit/s], shape (N, d); estimated from positions and times by
            finite differences when ``None``.
    """

    times: Array
    positions: Array
    velocities: Array | None = None

    def __post_init__(self) -> None:
        times = as_array("times", self.times, (None,))
        n = times.shape[0]
        if n < 2:
            raise ShapeError("times", times, "at least 2 samples per trajectory")
        if np.any(np.diff(times) <= 0.0):
            raise InvalidInputError("times", times, "strictly increasing sample times [s]")
        positions = as_array("positions", self.positions, (n, None))
        if positions.shape[1] < 1:
            raise ShapeError("positions", positions, "at least one spatial dimension")
        if self.velocities is None:
            velocities = np.gradient(positions, times, axis=0)
        else:
            velocities = as_array("velocities", self.velocities, positions.shape)
        for arr in (times, positions, velocities):
            arr.setflags(write=False)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "velocities", velocities)

    @property
    def dim(self) -> int:
        """Spatial dimension d."""
        return int(self.positions.shape[1])

    @property
    def duration(self) -> float:
        """Time from the first to the last sample [s]."""
        return float(self.times[-1] - self.times[0])


@dataclass(frozen=True)
class Demonstrations:
    """Trajectories towards one attractor.

    Attributes:
        trajectories: At least one :class:`Trajectory`, all of the same dimension.
        attractor: Target position, shape (d,); the mean of the trajectories' last positions when
            ``None``.
        name: Free label (LASA shape name, file stem).
    """

    trajectories: tuple[Trajectory, ...]
    attractor: Array | None = None
    name: str = ""

    def __post_init__(self) -> None:
        trajs = tuple(self.trajectories)
        if not trajs:
            raise InvalidInputError("trajectories", trajs, "at least one trajectory")
        for i, traj in enumerate(trajs):
            if not isinstance(traj, Trajectory):
                raise InvalidInputError(f"trajectories[{i}]", traj, "a Trajectory")
        d = trajs[0].dim
        for i, traj in enumerate(trajs):
            if traj.dim != d:
                raise ShapeError(
                    f"trajectories[{i}].positions", traj.positions, f"dimension {d} like the first"
                )
        if self.attractor is None:
            attractor = np.mean([t.positions[-1] for t in trajs], axis=0)
        else:
            attractor = as_array("attractor", self.attractor, (d,))
        attractor.setflags(write=False)
        positions = np.concatenate([t.positions for t in trajs])
        scale = float(np.abs(positions - attractor).max())
        if scale <= 1e-12 * max(1.0, float(np.abs(attractor).max())):
            raise InvalidInputError(
                "positions",
                positions,
                "trajectories that move: all points coincide with the attractor"
            )
        object.__setattr__(self, "trajectories", trajs)
        object.__setattr__(self, "attractor", attractor)

    @classmethod
    def from_arrays(
        cls,
        positions: Sequence[ArrayLike] | ArrayLike,
        times: Sequence[ArrayLike] | ArrayLike,
        velocities: Sequence[ArrayLike] | ArrayLike | None = None,
        attractor: ArrayLike | None = None,
        name: str = "",
    ) -> "Demonstrations":
        """Build from per-trajectory arrays (lists, or stacked (n_demos, N, d) arrays).

        ``times`` may be one shared (N,) array for stacked positions.
        """
        pos_list = [np.asarray(p, dtype=np.float64) for p in positions]
        if isinstance(times, np.ndarray) and times.ndim == 1:
            time_list = [times] * len(pos_list)
        else:
            time_list = [np.asarray(t, dtype=np.float64) for t in times]
        if len(time_list) != len(pos_list):
            raise ShapeError(
                "times", len(time_list), f"{len(pos_list)} time arrays, one per trajectory"
            )
        vel_list: list[Array | None]
        if velocities is None:
            vel_list = [None] * len(pos_list)
        else:
            vel_list = [np.asarray(v, dtype=np.float64) for v in velocities]
            if len(vel_list) != len(pos_list):
                raise ShapeError("velocities", len(vel_list), f"{len(pos_list)} velocity arrays")
        trajs = []
        for i, (p, t, v) in enumerate(zip(pos_list, time_list, vel_list)):
            try:
                trajs.append(Trajectory(t, p, v))
            except InvalidInputError as exc:
                raise type(exc)(f"trajectory {i}: {exc.field}", exc.value, exc.expected) from exc
        return cls(
            tuple(trajs), None if attractor is None else np.asarray(attractor, float), name
        )

    @property
    def dim(self) -> int:
        """Spatial dimension d."""
        return self.trajectories[0].dim

    @property
    def n_trajectories(self) -> int:
        """Number of trajectories."""
        return len(self.trajectories)

    def stacked(self) -> tuple[Array, Array]:
        """All samples relative to the attractor: positions (N, d) and velocities (N, d)."""
        pos = np.concatenate([t.positions for t in self.trajectories]) - self.attractor
        vel = np.concatenate([t.velocities for t in self.trajectories])
        return pos, vel


def _read_csv(path: Path) -> Demonstrations:
    # utf-8-sig: a spreadsheet's "CSV UTF-8" starts with a byte-order mark.
    with path.open(newline="", encoding="utf-8-sig") as handle:
        reader = csv.reader(handle)
        try:
            header = [h.strip() for h in next(reader)]
            rows = [row for row in reader if row and any(c.strip() for c in row)]
        except StopIteration:
            raise ConfigurationError(str(path), "empty file", "a CSV header row") from None
        except UnicodeDecodeError as exc:
            raise ConfigurationError(str(path), str(exc), "a UTF-8 CSV file") from None
    axes = [a for a in _AXES if a in header]
    required = {"demo", "t", "x"}
    if not required <= set(header) or axes != list(_AXES[: len(axes)]):
        raise ConfigurationError(
            str(path), header, "columns demo, t, x, y[, z] and optionally vx, vy[, vz]"
        )
    vel_axes = [f"v{a}" for a in axes]
    has_vel = all(v in header for v in vel_axes)
    if any(v in header for v in vel_axes) and not has_vel:
        raise ConfigurationError(str(path), header, f"all of {vel_axes} or none")
    try:
        table = np.array([[float(c) for c in row] for row in rows], dtype=np.float64)
    except ValueError as exc:
        raise ConfigurationError(str(path), str(exc), "numeric CSV cells") from exc
    if table.ndim != 2 or table.shape[0] == 0 or table.shape[1] != len(header):
        raise ConfigurationError(str(path), table.shape, f"rows of {len(header)} numeric cells")
    col = {h: i for i, h in enumerate(header)}
    ids = table[:, col["demo"]]
    pos = table[:, [col[a] for a in axes]]
    vel = table[:, [col[v] for v in vel_axes]] if has_vel else None
    return _split_flat(ids, table[:, col["t"]], pos, vel, path.stem)


def _split_flat(
    ids: Array, times: Array, pos: Array, vel: Array | None, name: str
) -> Demonstrations:
    ids = as_array("demo", ids, (None,))
    n = ids.shape[0]
    times = as_array("times", times, (n,))
    pos = as_array("positions", pos, (n, None))
    if vel is not None:
        vel = as_array("velocities", vel, pos.shape)
    pos_list, time_list, vel_list = [], [], []
    for demo_id in np.unique(ids):
        sel = np.flatnonzero(ids == demo_id)
        sel = sel[np.argsort(times[sel], kind="stable")]
        pos_list.append(pos[sel])
        time_list.append(times[sel])
        if vel is not None:
            vel_list.append(vel[sel])
    return Demonstrations.from_arrays(
        pos_list, time_list, vel_list if vel is not None else None, name=name
    )


def _read_npz(path: Path) -> Demonstrations:
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: np.asarray(data[k]) for k in data.files}
    if "positions" not in arrays or "times" not in arrays:
        raise ConfigurationError(str(path), sorted(arrays), "arrays 'positions' and 'times'")
    pos = arrays["positions"]
    vel = arrays.get("velocities")
    if pos.ndim == 3:
        times = arrays["times"]
        if times.ndim == 1:
            times = np.broadcast_to(times, pos.shape[:2])
        vel_list = None if vel is None else list(vel)
        return Demonstrations.from_arrays(list(pos), list(times), vel_list, name=path.stem)
    if pos.ndim == 2 and "demo" in arrays:
        return _split_flat(arrays["demo"], arrays["times"], pos, vel, path.stem)
    raise ConfigurationError(
        str(path), {k: v.shape for k, v in arrays.items()},
        "positions (n_demos, N, d) with times, or positions (N, d) with times (N,) and demo (N,)",
    )


def load_demonstrations(path: str | Path) -> Demonstrations:
    """Read demonstrations from a CSV or NPZ file (formats in the module docstring).

    Raises:
        ConfigurationError: Unknown suffix, missing columns or arrays, non-numeric cells.
        InvalidInputError: Degenerate trajectories (one sample, NaN, no motion).
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigurationError("DEMOS", str(path), "an existing .csv or .npz file")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        demos = _read_csv(path)
    elif suffix == ".npz":
        demos = _read_npz(path)
    else:
        raise ConfigurationError("DEMOS", str(path), "a file ending in .csv or .npz")
    logger.info(
        "read %d trajectories of dimension %d from %s", demos.n_trajectories, demos.dim, path
    )
    return demos


def save_demonstrations(demos: Demonstrations, path: str | Path) -> None:
    """Write ``demos`` as CSV or NPZ (flat form), chosen by the suffix of ``path``."""
    path = Path(path)
    ids = np.concatenate([np.full(len(t.times), i) for i, t in enumerate(demos.trajectories)])
    times = np.concatenate([t.times for t in demos.trajectories])
    pos = np.concatenate([t.positions for t in demos.trajectories])
    vel = np.concatenate([t.velocities for t in demos.trajectories])
    if path.suffix.lower() == ".npz":
        np.savez(path, demo=ids, times=times, positions=pos, velocities=vel)
        return
    if path.suffix.lower() != ".csv":
        raise ConfigurationError("path", str(path), "a file ending in .csv or .npz")
    if demos.dim > 3:
        raise ConfigurationError("demos.dim", demos.dim, "at most 3 dimensions for CSV")
    axes = list(_AXES[: demos.dim])
    header = ["demo", "t", *axes, *[f"v{a}" for a in axes]]
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for row in np.column_stack([ids, times, pos, vel]):
            writer.writerow([str(int(row[0])), *(repr(float(v)) for v in row[1:])])
