"""Streamline figure."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.learn.demos import Demonstrations
from coreach.learn.plot import plot_streamlines


def _demos(d: int) -> Demonstrations:
    t = np.linspace(0, 1, 30)
    pos = np.exp(-3 * t)[:, None] * np.ones(d)
    return Demonstrations.from_arrays([pos], [t], attractor=np.zeros(d))


def test_writes_png(tmp_path) -> None:
    path = plot_streamlines(
        lambda x: -x, _demos(2), tmp_path / "f.png", reproductions=[np.zeros((3, 2))]
    )
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_refuses_3d(tmp_path) -> None:
    with pytest.raises(ConfigurationError, match="2-D"):
        plot_streamlines(lambda x: -x, _demos(3), tmp_path / "f.png")
