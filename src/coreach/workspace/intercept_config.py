"""Settings of the feasible intercept search (:class:`~coreach.workspace.intercept.InterceptPlanner`),
validated on construction."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coreach._validate import check_finite_scalar
from coreach.exceptions import ConfigurationError, InvalidInputError

__all__ = ["InterceptConfig"]

_MAX_FRAMES_PER_PASS = 100_000
#: Most frames a resampled search (``time_step``) lays over the horizon: the grid is built per
#: re-plan, so its size is a cost per call.
_MAX_RESAMPLED_FRAMES = 100_000


@dataclass(frozen=True)
class InterceptConfig:
    """Settings of the intercept search.

    Attributes:
        horizon: How far ahead of ``now`` candidate frames are taken [s].
        time_step: Resample the path at this step [s] from ``now`` (linear interpolation of
            positions, normalised linear interpolation of orientations) before the search; None
            searches the path's own samples. At most 100,000 steps over the horizon.
        reaction_time: Time an arm needs before it moves at full speed (latency, acceleration)
            [s], added to every travel-time bound.
        min_score: Workspace score margin a target needs to count as reachable (log-likelihood
            units; 0 is the model's own threshold, > 0 keeps targets off the boundary).
        hysteresis_distance: Largest distance [m] between the previous intercept and the nearest
            feasible frame for which that frame is kept (rule 2); ``math.inf`` is the paper's
            rule without reset, 0 disables hysteresis (always the earliest frame).
        assignment_margin: Score advantage (log-likelihood units) another assignment needs to
            replace the previous one.
        permute_assignments: Try every injective assignment of arms to reaching points (for
            symmetric objects); otherwise arm ``j`` takes reaching point ``j``.
        refine: Interpolate between path samples when following the previous intercept.
        frames_per_pass: Most frames scored in one pass of the search (see the module
            docstring): bounds the cost of a re-plan whatever the path's sample rate; rule 1
            finds the earliest feasible frame exactly when the first feasible window is longer
            than ``horizon / (frames_per_pass - 1)``.
        lead_time: Rule 1's lead [s] (an extension of the paper's rule, 0 = the paper): from
            the earliest feasible frame, the latest frame at most this much later that is itself
            feasible (workspace and timing, same assignment) is taken instead, so that the arms
            meet the object further along its path (docs/core.md, "Where along the path the
            arms meet the object"). Rule 2 then follows that intercept as any other.
    """

    horizon: float = 1.0
    time_step: float | None = None
    reaction_time: float = 0.05
    min_score: float = 0.0
    hysteresis_distance: float = 0.2
    assignment_margin: float = 1.0
    permute_assignments: bool = False
    refine: bool = True
    frames_per_pass: int = 64
    lead_time: float = 0.0

    def __post_init__(self) -> None:
        _config_number("horizon", self.horizon, positive=True)
        if self.time_step is not None:
            step = _config_number("time_step", self.time_step, positive=True)
            if step > self.horizon:
                raise ConfigurationError(
                    "time_step", self.time_step, f"a step <= horizon ({self.horizon} s)"
                )
            if self.horizon / step > _MAX_RESAMPLED_FRAMES:
                raise ConfigurationError(
                    "time_step", self.time_step,
                    f"a step >= horizon / {_MAX_RESAMPLED_FRAMES} (at most {_MAX_RESAMPLED_FRAMES} frames)",
                )
        _config_number("reaction_time", self.reaction_time)
        lead = _config_number("lead_time", self.lead_time)
        if lead > self.horizon:
            raise ConfigurationError("lead_time", self.lead_time, f"a lead <= horizon ({self.horizon} s)")
        _config_number("hysteresis_distance", self.hysteresis_distance, allow_inf=True)
        _config_number("assignment_margin", self.assignment_margin, allow_inf=True)
        try:
            check_finite_scalar("min_score", self.min_score)
        except InvalidInputError as exc:
            raise ConfigurationError("min_score", self.min_score, "a finite number") from exc
        for name in ("permute_assignments", "refine"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigurationError(name, getattr(self, name), "a bool")
        per_pass = self.frames_per_pass
        if isinstance(per_pass, (bool, np.bool_)) or not isinstance(per_pass, (int, np.integer)) or not (
            8 <= per_pass <= _MAX_FRAMES_PER_PASS
        ):
            raise ConfigurationError(
                "frames_per_pass", per_pass, f"an integer from 8 to {_MAX_FRAMES_PER_PASS}"
            )
        object.__setattr__(self, "frames_per_pass", int(per_pass))
        # Plain floats from here on (an int or numpy scalar from a TOML file or a caller would
        # reach the compiled search as another argument type, compiled in the first re-plan).
        for name in ("horizon", "reaction_time", "hysteresis_distance", "assignment_margin", "min_score", "lead_time"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if self.time_step is not None:
            object.__setattr__(self, "time_step", float(self.time_step))


def _config_number(
    name: str, value: object, *, positive: bool = False, allow_inf: bool = False
) -> float:
    """``value`` as a float >= 0 (> 0 if ``positive``; inf only if ``allow_inf``)."""
    expected = "a number > 0" if positive else "a number >= 0"
    expected += "" if allow_inf else " (finite)"
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ConfigurationError(name, value, expected)
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, ArithmeticError) as exc:
        raise ConfigurationError(name, value, expected) from exc
    bad_inf = math.isinf(number) and not allow_inf
    if math.isnan(number) or number < 0.0 or (positive and number == 0.0) or bad_inf:
        raise ConfigurationError(name, value, expected)
    return number
