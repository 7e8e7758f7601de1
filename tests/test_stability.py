"""The Eq. (7) certificate of Theorem 1."""

import numpy as np
import pytest

from coreach import UnstableSystemError
from coreach.ds.lpv import spring_damper_matrix as sd
from coreach.ds.stability import certify, solve_common_lyapunov


def test_stable_set_is_certified_and_verified() -> None:
    A_k = np.stack([sd(100, 20), sd(25, 10), sd(400, 30)])
    A_R = np.stack([sd(400, 40), sd(900, 60)])
    cert = certify(A_k, A_R)
    assert cert.certified and cert.margin_V > 0 and np.all(cert.margins_R > 0)
    # The returned matrices really satisfy Eq. 7, checked independently of the solver.
    for A in A_k:
        L = cert.P_V @ A + A.T @ cert.P_V
        assert np.linalg.eigvalsh(L).max() <= -cert.margin_V + 1e-6
    for P, A in zip(cert.P_R, A_R, strict=False):
        assert np.linalg.eigvalsh(P).min() >= 1.0 - 1e-6
        assert np.linalg.eigvalsh(P @ A + A.T @ P).max() < 0


def test_unstable_component_is_named() -> None:
    bad = sd(100, 20)
    bad[3, 3] = +5.0  # negative damping on x
    with pytest.raises(UnstableSystemError, match=r"A_k\[1\]") as err:
        certify(np.stack([sd(100, 20), bad]), sd(400, 40))
    assert err.value.matrix == "A_k[1]"


def test_unstable_arm_is_named() -> None:
    bad = sd(400, 40)
    bad[4, 1] = +400.0  # a spring that pushes away on y
    with pytest.raises(UnstableSystemError, match=r"A_R\[1\]"):
        certify(sd(100, 20), np.stack([sd(400, 40), bad]))


def test_hurwitz_components_without_common_lyapunov_are_refused() -> None:
    # Each is Hurwitz, but the switched pair is the classic example with no common P.
    A1 = np.array([[-1.0, 10.0], [0.0, -1.0]])
    A2 = np.array([[-1.0, 0.0], [10.0, -1.0]])
    assert solve_common_lyapunov(A1).certified and solve_common_lyapunov(A2).certified
    with pytest.raises(UnstableSystemError, match="no common P_V"):
        certify(np.stack([A1, A2]), A1)
