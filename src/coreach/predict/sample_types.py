"""The argument types of a tracker measurement: the stream's usual ones, and programming errors.

A wrong *type* (a bool time stamp, a string position) is a programming error and raises; a
bad *value* (NaN, wrong length, off the time line) is the measurement gate's to count
(:mod:`coreach.predict.hygiene`), never an exception.
"""

from __future__ import annotations

import numbers
from decimal import Decimal
from typing import Any

import numpy as np

from coreach.exceptions import InvalidInputError

__all__ = ["is_stream_sample", "check_sample_types"]

_NOT_REAL = (bool, np.bool_, str, bytes, complex, np.complexfloating)


def is_stream_sample(t: Any, p: Any, q: Any) -> bool:
    """True for the stream's usual types: a float time [s], float or integer arrays of shape
    (3,) [m] and (4,) (what the compiled per-sample path takes without conversion)."""
    return (
        (type(t) is float or type(t) is np.float64)
        and type(p) is np.ndarray and type(q) is np.ndarray
        and p.shape == (3,) and q.shape == (4,)
        and p.dtype.kind in "iuf" and q.dtype.kind in "iuf"
    )


def check_sample_types(t: Any, p: Any, q: Any) -> None:
    """Raise for arguments of a type no measurement can have (programming errors).

    Raises:
        InvalidInputError: ``t`` is a bool, string, complex or other non-real object, or
            ``p`` / ``q`` is a string or holds non-real entries.
    """
    if (
        type(t) is float and type(p) is np.ndarray and type(q) is np.ndarray
        and p.dtype.kind in "iuf" and q.dtype.kind in "iuf"
    ):
        # The stream's usual types: nothing else to look at.
        return
    if t is not None and (isinstance(t, _NOT_REAL) or not isinstance(t, (numbers.Real, np.ndarray, Decimal))):
        raise InvalidInputError("t", t, "a real time stamp [s] (int or float; None for a missing sample)")
    if isinstance(t, np.ndarray) and (t.shape != () or t.dtype.kind not in "iuf"):
        raise InvalidInputError("t", t, "a real scalar time stamp [s]")
    for name, value in (("p_in_world", p), ("q_in_world", q)):
        if value is None:
            continue
        if isinstance(value, (str, bytes, dict, set)):
            raise InvalidInputError(name, value, "a numeric sequence or array (None for a missing sample)")
        kind = value.dtype.kind if isinstance(value, np.ndarray) else None
        if kind is None:
            try:
                kind = np.asarray(value).dtype.kind
            except (TypeError, ValueError):
                # Ragged or odd sequences: a malformed value, counted by the filter.
                continue
        if kind not in "iufO":
            raise InvalidInputError(name, value, "real numbers (not bool, complex or text)")
