"""Exception hierarchy of coreach.

Every error raised for bad input names the offending field, the value received and what was
expected, so that a user can fix the call without reading the source.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "CoreachError",
    "InvalidInputError",
    "ShapeError",
    "NonFiniteError",
    "ConfigurationError",
    "UnstableSystemError",
    "CertificateError",
    "DivergenceError",
]


def _describe(value: Any) -> str:
    """Return a short, log-friendly rendering of ``value``."""
    if isinstance(value, np.ndarray):
        if value.size <= 8:
            return f"array(shape={value.shape}, values={np.array2string(value.ravel(), precision=4)})"
        return f"array(shape={value.shape}, dtype={value.dtype})"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


class CoreachError(Exception):
    """Base class of every error raised by coreach."""


class InvalidInputError(CoreachError, ValueError):
    """An argument has a wrong value.

    Attributes:
        field: Name of the offending argument or configuration field.
        value: The value received.
        expected: Human-readable description of what was expected.
    """

    def __init__(self, field: str, value: Any, expected: str) -> None:
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{field}: got {_describe(value)}, expected {expected}")


class ShapeError(InvalidInputError):
    """An array argument has the wrong shape."""


class NonFiniteError(InvalidInputError):
    """An array argument contains NaN or infinity."""


class ConfigurationError(InvalidInputError):
    """A configuration object (dataclass, TOML, file) is invalid."""


class UnstableSystemError(CoreachError):
    """A dynamical system fails its stability certificate (paper Eq. 7).

    Attributes:
        matrix: Name of the failing matrix, e.g. ``"A_k[1]"`` or ``"A_R[0]"``.
        detail: Why it failed (eigenvalue, LMI margin, solver status).
    """

    def __init__(self, matrix: str, detail: str) -> None:
        self.matrix = matrix
        self.detail = detail
        super().__init__(f"{matrix} is not certified stable: {detail}")


class CertificateError(CoreachError):
    """The LMI solver could not be run or returned an unusable answer."""


class DivergenceError(CoreachError):
    """The closed loop left the range a working loop stays in, at run time (e.g. the arm-state
    estimate ran away from the measured arms): what it plans can no longer be trusted, and the
    control loop brakes the arms to rest (a planning fault).

    Attributes:
        field: What diverged. value: Its value. expected: The range a working loop stays in.
    """

    def __init__(self, field: str, value: Any, expected: str) -> None:
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{field}: got {_describe(value)}, expected {expected}")
