"""Recorded flights placed in a cell: a motion-capture flight rotated and shifted to cross it.

A flight recorded in another lab's frame (the real ball flights of ``tests/data/real_ball``, a
user's capture) becomes a replayable object path of the simulated cell:

1. the samples from ``lead_s`` before the release to ``tail_s`` after the chosen interception
   instant ``t_release + intercept_after_s`` are kept, every real artefact included (dropouts,
   offset runs, stale frames, drag);
2. the flight's horizontal velocity at the interception instant, fitted by least squares to the
   samples within ``fit_half_window_s``, is turned about the vertical onto the approach direction
   (towards -x by default, where the default cell's arms face the incoming object);
3. the path is shifted so that it passes through ``aim_point`` at the interception instant, and
   its clock so that t = 0 is ``lead_s`` before the release (a dropout there leaves the first
   pose held until the first sample);
4. the object's orientation is constant (a ball has none): ``q_object``, the rod lying across
   the approach (its long axis, object-frame y, horizontal and at right angles to x).

Gravity is vertical in both frames (z up), so a rotation about z and a shift keep the flight
physical.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array
from coreach.exceptions import InvalidInputError
from coreach.sim.trajectory_file import ObjectTrajectory
from coreach.so3 import quat_normalize

__all__ = ["place_flight"]

Array = NDArray[np.float64]

_GRAVITY = np.array([0.0, 0.0, -9.81])


def place_flight(
    times: ArrayLike,
    positions: ArrayLike,
    t_release: float,
    aim_point: ArrayLike = (0.62, 0.0, 0.52),
    *,
    intercept_after_s: float = 0.6,
    lead_s: float = 0.1,
    tail_s: float = 0.3,
    approach: ArrayLike = (-1.0, 0.0, 0.0),
    q_object: ArrayLike = (1.0, 0.0, 0.0, 0.0),
    fit_half_window_s: float = 0.1,
) -> ObjectTrajectory:
    """A recorded flight as an object path of the cell (module docstring).

    Args:
        times: Sample times (m,) [s], strictly increasing, in the recording's clock.
        positions: Sample positions (m, 3) [m], recording frame with z up.
        t_release: Release time [s] in the recording's clock.
        aim_point: Where the object is at the interception instant, cell frame [m].
        intercept_after_s: Interception instant after the release [s].
        lead_s: Samples kept before the release [s] (the hand's last motion).
        tail_s: Samples kept after the interception instant [s].
        approach: Horizontal direction the object travels at the interception instant.
        q_object: The object's constant orientation (w, x, y, z) in the cell.
        fit_half_window_s: Half width of the window of the velocity fit [s].

    Raises:
        InvalidInputError: Too few samples around the interception instant for the velocity, or
            no horizontal motion there.
    """
    t = as_array("times", times, (None,))
    p = as_array("positions", positions, (t.shape[0], 3))
    aim = as_array("aim_point", aim_point, (3,))
    heading = as_array("approach", approach, (3,))[:2]
    q = quat_normalize(as_array("q_object", q_object, (4,)))
    t_int = float(t_release) + float(intercept_after_s)
    keep = (t >= t_release - lead_s) & (t <= t_int + tail_s)
    if not np.any(keep):
        raise InvalidInputError("times", (float(t[0]), float(t[-1])), f"samples between {t_release - lead_s:.3f} and {t_int + tail_s:.3f} s")
    near = np.abs(t - t_int) <= fit_half_window_s
    if np.count_nonzero(near) < 3:
        raise InvalidInputError(
            "times", int(np.count_nonzero(near)), f"at least 3 samples within {fit_half_window_s} s of t = {t_int:.3f} s"
        )
    # Position and velocity at t_int: the nearby samples minus gravity's share, fitted by a line
    # (drag changes the velocity by about 1 % over the window).
    h = t[near] - t_int
    design = np.stack([np.ones(h.size), h], axis=1)
    free = p[near] - 0.5 * np.outer(h * h, _GRAVITY)
    coef, *_ = np.linalg.lstsq(design, free, rcond=None)
    p_int, v_int = coef[0], coef[1]
    speed_h = math.hypot(v_int[0], v_int[1])
    if speed_h < 0.1 or np.linalg.norm(heading) < 1e-9:
        raise InvalidInputError("positions", speed_h, "a horizontal speed >= 0.1 m/s at the interception instant")
    yaw = math.atan2(heading[1], heading[0]) - math.atan2(v_int[1], v_int[0])
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    p_cell = (p[keep] - p_int) @ R.T + aim
    t_cell = t[keep] - (float(t_release) - lead_s)
    return ObjectTrajectory(times=t_cell, positions=p_cell, orientations=np.tile(q, (t_cell.size, 1)))
