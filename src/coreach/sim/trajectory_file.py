"""Recorded object trajectories: CSV ``t,px,py,pz,qw,qx,qy,qz`` replayed as the object's motion.

File format: a header line with exactly these eight column names (in this order), then one row
per sample; world frame, SI units, quaternions (w, x, y, z), t = 0 at the start of the run.
Spacing may be irregular; times must increase strictly. Blank lines and lines starting with ``#``
are ignored, and so is a UTF-8 byte-order mark (a spreadsheet's "CSV UTF-8"). Between samples the
position is interpolated linearly and the orientation by slerp; before the first and after the
last sample the end poses are held.

:func:`write_trajectory_csv` writes the same format (``coreach run --export-trajectory``), every
number with the digits that read back to the same float, so a written path loads unchanged.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array
from coreach.exceptions import ConfigurationError, InvalidInputError
from coreach.so3 import quat_align_sign, quat_slerp

__all__ = [
    "TRAJECTORY_COLUMNS",
    "TrajectoryFileError",
    "ObjectTrajectory",
    "load_trajectory_csv",
    "write_trajectory_csv",
]

Array = NDArray[np.float64]

TRAJECTORY_COLUMNS = ("t", "px", "py", "pz", "qw", "qx", "qy", "qz")


class TrajectoryFileError(ConfigurationError):
    """A trajectory file is malformed; the message names the file, line and column."""

    def __init__(self, path: str, line: int, column: str | None, value: object, expected: str) -> None:
        self.path = path
        self.line = line
        self.column = column
        where = path + (f", line {line}" if line else "") + (f", column {column!r}" if column else "")
        super().__init__(where, value, expected)


@dataclass(frozen=True)
class ObjectTrajectory:
    """A sampled object path, interpolated on demand.

    Attributes:
        times: Sample times [s], strictly increasing, shape (m,).
        positions: Positions [m], world frame, shape (m, 3).
        orientations: Unit quaternions (w, x, y, z), sign-consistent, shape (m, 4).
    """

    times: Array
    positions: Array
    orientations: Array

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def _locate(self, t: float) -> tuple[int, float]:
        times = self.times
        if len(times) == 1 or t <= times[0]:
            return 0, 0.0
        if t >= times[-1]:
            return len(times) - 2, 1.0
        i = int(np.searchsorted(times, t, side="right")) - 1
        return i, (t - times[i]) / (times[i + 1] - times[i])

    def pose(self, t: float) -> tuple[Array, Array]:
        """Position [m] (linear interpolation) and orientation (slerp) at time ``t`` [s]."""
        if len(self.times) == 1:
            return self.positions[0].copy(), self.orientations[0].copy()
        i, a = self._locate(t)
        p = (1.0 - a) * self.positions[i] + a * self.positions[i + 1]
        q = quat_slerp(self.orientations[i], self.orientations[i + 1], a)
        return p, q

    def velocity(self, t: float) -> Array:
        """Linear velocity [m/s] of the interpolated path (zero outside the samples)."""
        if len(self.times) == 1 or t < self.times[0] or t > self.times[-1]:
            return np.zeros(3)
        i, _ = self._locate(t)
        return (self.positions[i + 1] - self.positions[i]) / (self.times[i + 1] - self.times[i])


def load_trajectory_csv(path: str | Path) -> ObjectTrajectory:
    """Read and validate a trajectory CSV file.

    Raises:
        TrajectoryFileError: Missing or wrong header, wrong number of fields, a value that is not a
            finite number, times not strictly increasing or negative, a zero quaternion, fewer than
            one sample. The message names the line (1-based) and the column.
    """
    name = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise TrajectoryFileError(name, 0, None, exc.strerror or str(exc), "a readable CSV file") from exc
    except UnicodeDecodeError as exc:
        raise TrajectoryFileError(name, 0, None, str(exc), "a UTF-8 CSV file") from exc
    rows: list[tuple[int, list[str]]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        rows.append((lineno, next(csv.reader([stripped]))))
    if not rows:
        raise TrajectoryFileError(name, 1, None, "", "a header 't,px,py,pz,qw,qx,qy,qz' and samples")
    head_line, header = rows[0]
    header = [h.strip() for h in header]
    if tuple(header) != TRAJECTORY_COLUMNS:
        for k, want in enumerate(TRAJECTORY_COLUMNS):
            have = header[k] if k < len(header) else None
            if have != want:
                raise TrajectoryFileError(
                    name, head_line, want if have is None else have, ",".join(header),
                    f"the header 't,px,py,pz,qw,qx,qy,qz' (column {k + 1} should be {want!r})",
                )
        raise TrajectoryFileError(
            name, head_line, header[len(TRAJECTORY_COLUMNS)], ",".join(header),
            "exactly 8 columns 't,px,py,pz,qw,qx,qy,qz'",
        )
    if len(rows) < 2:
        raise TrajectoryFileError(name, head_line + 1, None, "", "at least one sample after the header")
    data = np.empty((len(rows) - 1, 8))
    for r, (lineno, fields) in enumerate(rows[1:]):
        if len(fields) != 8:
            column = TRAJECTORY_COLUMNS[len(fields)] if len(fields) < 8 else None
            raise TrajectoryFileError(name, lineno, column, ",".join(fields), f"8 fields, got {len(fields)}")
        for c, raw in enumerate(fields):
            try:
                value = float(raw)
            except ValueError:
                raise TrajectoryFileError(name, lineno, TRAJECTORY_COLUMNS[c], raw, "a number") from None
            if not np.isfinite(value):
                raise TrajectoryFileError(name, lineno, TRAJECTORY_COLUMNS[c], raw, "a finite number")
            data[r, c] = value
        if data[r, 0] < 0.0:
            raise TrajectoryFileError(name, lineno, "t", fields[0], "a time >= 0 [s]")
        if r > 0 and data[r, 0] <= data[r - 1, 0]:
            raise TrajectoryFileError(
                name, lineno, "t", fields[0], f"a time greater than the previous one ({data[r - 1, 0]:g})"
            )
        norm = float(np.linalg.norm(data[r, 4:]))
        if norm < 1e-9:
            raise TrajectoryFileError(name, lineno, "qw", ",".join(fields[4:]), "a non-zero quaternion")
        data[r, 4:] /= norm
    q = data[:, 4:].copy()
    for i in range(1, len(q)):
        q[i] = quat_align_sign(q[i], q[i - 1])
    return ObjectTrajectory(times=data[:, 0].copy(), positions=data[:, 1:4].copy(), orientations=q)


def write_trajectory_csv(
    path: str | Path,
    times: ArrayLike,
    positions: ArrayLike,
    orientations: ArrayLike,
    comment: str | None = None,
) -> Path:
    """Write an object path in the format :func:`load_trajectory_csv` reads.

    Every value is written as the shortest decimal that reads back to the same float, so
    ``load_trajectory_csv(write_trajectory_csv(p, t, x, q))`` returns ``t`` and ``x`` bit for bit
    and ``q`` up to its normalisation (a few 1e-16 for unit quaternions) and, where consecutive
    quaternions have opposite signs, the loader's sign alignment.

    Args:
        path: The CSV file to write (its directory must exist; an existing file is replaced).
        times: Sample times [s] (m,), >= 0 and strictly increasing, t = 0 at the start of the run.
        positions: Positions [m] (m, 3), world frame.
        orientations: Quaternions (w, x, y, z) (m, 4), non-zero.
        comment: Optional text written as ``#`` lines before the header (ignored when read).

    Returns:
        The path written.

    Raises:
        ShapeError: Wrong shapes or no sample.
        NonFiniteError: NaN or infinity.
        InvalidInputError: Negative or non-increasing times, a zero quaternion, or a comment line
            that would not read back as a comment.
    """
    t = as_array("times", times, (None,))
    m = t.shape[0]
    if m < 1:
        raise InvalidInputError("times", t, "at least one sample")
    p = as_array("positions", positions, (m, 3))
    q = as_array("orientations", orientations, (m, 4))
    if t[0] < 0.0:
        raise InvalidInputError("times[0]", float(t[0]), "a time >= 0 [s]")
    steps = np.diff(t)
    if np.any(steps <= 0.0):
        k = int(np.argmax(steps <= 0.0)) + 1
        raise InvalidInputError(f"times[{k}]", float(t[k]), f"a time greater than times[{k - 1}] = {t[k - 1]!r}")
    norms = np.linalg.norm(q, axis=1)
    if np.any(norms < 1e-9):
        k = int(np.argmax(norms < 1e-9))
        raise InvalidInputError(f"orientations[{k}]", q[k], "a non-zero quaternion (w, x, y, z)")
    lines = []
    if comment is not None:
        if "\r" in comment:
            raise InvalidInputError("comment", comment, "text without carriage returns")
        lines += [f"# {line}" for line in comment.split("\n")]
    lines.append(",".join(TRAJECTORY_COLUMNS))
    # repr of a Python float is the shortest string that float() reads back exactly.
    lines += [",".join(map(repr, row)) for row in np.column_stack([t, p, q]).tolist()]
    out = Path(path)
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out
