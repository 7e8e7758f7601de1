"""Test-suite settings shared by every module.

Hypothesis draws its examples from a fixed seed (``derandomize``) and keeps no example database:
the same tree always runs the same cases, as the project's rule on seeded randomness asks.
"""

import pytest
from hypothesis import settings

settings.register_profile("coreach", derandomize=True, database=None)
settings.load_profile("coreach")


@pytest.fixture
def offline_virtual_cell():
    """Make virtual cells with no sockets but the robot server's on a free loopback port (a
    test drives their interpolator and servos by hand); all closed after the test."""
    from coreach.live.virtual_cell import VirtualCell, VirtualCellConfig
    from coreach.robots.cell_config import CellConfig, default_cell_path

    cells = []

    def make(task: str = "handover", seed: int = 8):
        vc = VirtualCell(
            task,
            seed,
            CellConfig.from_toml(default_cell_path()),
            config=VirtualCellConfig(robot_bind=("127.0.0.1", 0), natnet_bind=None),
        )
        cells.append(vc)
        return vc

    yield make
    for vc in cells:
        vc.close()
