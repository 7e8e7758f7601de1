"""Unconstrained GMR baseline."""

from __future__ import annotations

import numpy as np

from coreach.learn.demos import Demonstrations
from coreach.learn.evaluate import evaluate
from coreach.learn.gmr import fit_gmr
from coreach.learn.lasa import load_lasa


def test_gmr_fits_velocities_but_has_no_equilibrium_guarantee() -> None:
    demos = load_lasa("Angle")
    gmr = fit_gmr(demos)
    ev = evaluate(gmr.velocity, demos)
    speeds = np.concatenate([np.linalg.norm(t.velocities, axis=1) for t in demos.trajectories])
    assert ev.rmse < 0.2 * speeds.max()
    # Nothing pins f(x*) = 0: the regression is non-zero at the attractor and reproductions stop
    # short of it, which is what the certified LPV-DS fixes.
    assert np.linalg.norm(gmr.velocity(demos.attractor)) > 1.0
    assert not ev.converged


def test_gmr_on_linear_data_is_linear() -> None:
    from scipy.linalg import expm

    a = np.array([[-1.0, 0.5], [-0.5, -1.0]])
    t = np.linspace(0, 3, 150)
    rng = np.random.default_rng(0)
    pos = [np.stack([expm(a * s) @ x0 for s in t]) for x0 in rng.normal(size=(3, 2))]
    demos = Demonstrations.from_arrays(pos, [t] * 3, [p @ a.T for p in pos], attractor=np.zeros(2))
    gmr = fit_gmr(demos, max_components=1)
    assert np.allclose(gmr.gains[0], a, atol=0.02)
    x = rng.normal(size=(10, 2)) * 0.3
    assert np.allclose(gmr.velocity(x), x @ a.T, atol=0.02)
