"""A learned LPV-DS as the virtual object's A(theta): certified by the planner, and it converges.

The Theorem 1 test of the core, run with learned dynamics: a 3-D model is learned (in metres) from
curved demonstrations, its second-order form is given to :class:`coreach.planner.Planner`, and a
kinematic closed loop with two arms must bring both end-effectors onto their reaching points,
with the virtual object following the learned streamlines rather than the straight line of the
default spring-damper.
"""

from __future__ import annotations

import numpy as np
import pytest

from coreach.harness import KinematicArms, StaticObject, run_closed_loop
from coreach.learn.demos import Demonstrations
from coreach.learn.evaluate import lpv_field, simulate
from coreach.learn.fit import fit_lpv_ds
from coreach.planner import Planner, PlannerConfig

_TARGET = np.array([0.6, 0.0, 0.4])  # object (intercept) position [m]
_REACH = np.array([[0.0, 0.12, 0.0], [0.0, -0.12, 0.0]])  # reaching points in the object frame [m]


def _curved_field(e: np.ndarray) -> np.ndarray:
    """A stable 3-D field that swirls about z far out and heads straight in near the target."""
    r = np.linalg.norm(e, axis=-1, keepdims=True)
    swirl = np.clip(r / 0.2, 0.0, 1.0) * 3.0
    x, y, z = e[..., 0:1], e[..., 1:2], e[..., 2:3]
    return np.concatenate([-1.5 * x - swirl * y, -1.5 * y + swirl * x, -2.0 * z], axis=-1)


@pytest.fixture(scope="module")
def learned():
    starts = np.array([[0.35, 0.1, 0.2], [0.3, -0.25, 0.1], [-0.1, 0.35, -0.15], [0.25, 0.3, 0.25]])
    dt = 0.01
    rolls = simulate(_curved_field, starts, dt, 400)
    t = np.arange(rolls.shape[0]) * dt
    pos = [rolls[:, j] + _TARGET for j in range(len(starts))]
    vel = [_curved_field(rolls[:, j]) for j in range(len(starts))]
    demos = Demonstrations.from_arrays(pos, [t] * len(starts), vel, attractor=_TARGET, name="swirl")
    return demos, fit_lpv_ds(demos)


def _arms_at(vo_position: np.ndarray) -> KinematicArms:
    q = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    return KinematicArms(position=vo_position + _REACH, orientation=q)


def test_learned_model_fits_and_is_certified(learned) -> None:
    demos, result = learned
    model = result.model
    assert model.dim == 3 and model.certified
    pos, vel = demos.stacked()
    rmse = np.sqrt(np.mean(np.sum((model.velocity(pos + _TARGET) - vel) ** 2, axis=1)))
    assert rmse < 0.1 * np.linalg.norm(vel, axis=1).max()


def test_planner_with_learned_vo_converges(learned) -> None:
    demos, result = learned
    model = result.model
    planner = Planner(PlannerConfig(p_reach_in_object=_REACH, vo_dynamics=model.second_order()))
    # The planner certified Eq. 7 with the learned vertices (it raises otherwise).
    assert planner.certificate.certified
    assert planner.certificate.P_V.shape == (6, 6)
    start = _TARGET + np.array([0.3, -0.25, 0.1])
    res = run_closed_loop(planner, StaticObject(_TARGET), _arms_at(start), duration=5.0, dt=0.004)
    err = res.reach_error()
    assert np.all(np.isfinite(err))
    assert err[-1].max() < 0.005  # both arms on their reaching points within 5 mm
    assert np.linalg.norm(res.vo_position[-1] - _TARGET) < 0.005
    # Lyapunov-like behaviour: after the velocity has caught up, the VO never moves away for long.
    dist = np.linalg.norm(res.vo_position - _TARGET, axis=1)
    assert dist[-1] < 0.02 * dist[0]


def test_learned_vo_follows_learned_streamlines(learned) -> None:
    """The VO moves as the learned second-order system says, not along the default's path.

    With ideal arms the coupling terms cancel (U_j = x_V_j_dot), so the VO error obeys
    ``e_dot = A(theta(e)) e``: the roll-out of ``model.second_order()`` from rest.
    """
    model = learned[1].model
    start = _TARGET + np.array([0.3, -0.25, 0.1])
    dt = 0.004
    paths = {}
    for name, dyn in (("learned", model.second_order()), ("default", None)):
        planner = Planner(PlannerConfig(p_reach_in_object=_REACH, vo_dynamics=dyn))
        res = run_closed_loop(planner, StaticObject(_TARGET), _arms_at(start), duration=2.0, dt=dt)
        paths[name] = res.vo_position
    x0 = np.r_[start - _TARGET, 0.0, 0.0, 0.0][None]
    steps = len(paths["learned"]) - 1
    ref = simulate(lpv_field(model.second_order()), x0, dt, steps)[:, 0, :3] + _TARGET
    learned_dev = np.linalg.norm(paths["learned"] - ref, axis=1).max()
    default_dev = np.linalg.norm(paths["default"] - ref, axis=1).max()
    assert learned_dev < 0.01
    assert default_dev > 0.1  # measured 0.25 m (learned: 3.6 mm)
    # The learned path swirls away from the straight start-target segment; the default does not.
    seg = (_TARGET - start) / np.linalg.norm(_TARGET - start)

    def off_line(path: np.ndarray) -> float:
        rel = path - start
        return float(np.linalg.norm(rel - np.outer(rel @ seg, seg), axis=1).max())

    assert off_line(paths["learned"]) > 0.1
    assert off_line(paths["default"]) < 1e-6
