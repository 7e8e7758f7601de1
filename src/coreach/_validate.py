"""Argument validation shared by every module (internal)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach.exceptions import ConfigurationError, InvalidInputError, NonFiniteError, ShapeError

__all__ = ["as_array", "as_quaternion", "as_unit_vector", "check_positive", "check_range", "check_finite_scalar"]

# Array kinds converted to float64: bool, signed/unsigned integers, floats, and objects
# (Fraction, Decimal, mixed lists), whose conversion is checked element by element.
_REAL_KINDS = frozenset("biufO")


def as_array(
    field: str,
    value: ArrayLike,
    shape: tuple[int | None, ...] | None = None,
    *,
    finite: bool = True,
) -> NDArray[np.float64]:
    """Convert ``value`` to a float64 array and check its shape and finiteness.

    Args:
        field: Name used in the error message.
        value: Anything ``np.asarray`` accepts.
        shape: Expected shape; ``None`` entries match any length.
        finite: Refuse NaN and infinity.

    Raises:
        ShapeError: Wrong number of dimensions or wrong length.
        NonFiniteError: NaN or infinity present while ``finite`` is true.
    """
    if isinstance(value, np.ndarray) and value.dtype == np.float64:
        arr = value
    else:
        try:
            raw = np.asarray(value)
            # Complex, text and other kinds would be cast silently (imaginary part dropped,
            # "1.5" parsed): a wrong type is a programming error, refused like any other.
            if raw.dtype.kind not in _REAL_KINDS:
                raise TypeError(f"dtype {raw.dtype}")
            arr = raw.astype(np.float64, copy=False)
        except (TypeError, ValueError, ArithmeticError) as exc:
            raise InvalidInputError(field, value, "a real numeric array") from exc
    if shape is not None:
        ok = arr.ndim == len(shape) and all(
            want is None or have == want for have, want in zip(arr.shape, shape, strict=False)
        )
        if not ok:
            spec = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
            raise ShapeError(field, arr, f"shape {spec}, got shape {arr.shape}")
    if finite and not np.isfinite(arr).all():
        raise NonFiniteError(field, arr, "finite values (no NaN or inf)")
    return arr


def as_quaternion(field: str, value: ArrayLike, *, batch: bool = False) -> NDArray[np.float64]:
    """Validate a unit quaternion (w, x, y, z), or a batch (n, 4), and normalise it.

    Raises:
        InvalidInputError: Norm below 1e-9 (a zero quaternion has no orientation).
    """
    arr = as_array(field, value, (None, 4) if batch else (4,))
    norms = np.linalg.norm(arr, axis=-1, keepdims=True)
    if np.any(norms < 1e-9):
        raise InvalidInputError(field, arr, "a non-zero quaternion (w, x, y, z)")
    return arr / norms


def as_unit_vector(field: str, value: ArrayLike) -> NDArray[np.float64]:
    """A direction (3,): finite, of norm >= 1e-9, returned normalised.

    Raises:
        ConfigurationError: A zero vector (it has no direction).
    """
    arr = as_array(field, value, (3,))
    norm = float(np.linalg.norm(arr))
    if norm < 1e-9:
        raise ConfigurationError(field, arr, "a non-zero direction (x, y, z)")
    return arr / norm


def check_finite_scalar(field: str, value: Any) -> float:
    """Return ``value`` as a finite float, or raise :class:`NonFiniteError`.

    bool and text are refused (:class:`InvalidInputError`) although ``float()`` takes them:
    ``True`` or ``"1.5"`` for a number is a programming error, and a complex number would lose
    its imaginary part.
    """
    if isinstance(value, (bool, np.bool_, str, bytes, complex, np.complexfloating)):
        raise InvalidInputError(field, value, "a real number")
    try:
        out = float(value)
    except (TypeError, ValueError, ArithmeticError) as exc:
        raise InvalidInputError(field, value, "a real number") from exc
    if not math.isfinite(out):
        raise NonFiniteError(field, value, "a finite number")
    return out


def check_positive(field: str, value: Any, *, config: bool = True) -> float:
    """Return ``value`` as a float if finite and > 0."""
    out = check_finite_scalar(field, value)
    if out <= 0.0:
        cls = ConfigurationError if config else InvalidInputError
        raise cls(field, value, "a finite number > 0")
    return out


def check_range(
    field: str, value: Any, low: float, high: float, *, config: bool = True
) -> float:
    """Return ``value`` as a float if finite and in the closed interval [low, high]."""
    out = check_finite_scalar(field, value)
    if not (low <= out <= high):
        cls = ConfigurationError if config else InvalidInputError
        raise cls(field, value, f"a number in [{low}, {high}]")
    return out
