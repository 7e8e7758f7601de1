"""Tests of ``coreach workspace learn`` and of bringing your own arm end to end: the worked URDF
example of docs/robots.md runs ``coreach run handover`` with nothing but its TOML files."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from coreach.cli import main

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "urdf_arm"


@pytest.fixture(scope="module")
def example(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the example (its workspace cache is written next to the URDF)."""
    copy = tmp_path_factory.mktemp("byo") / "urdf_arm"
    shutil.copytree(EXAMPLE, copy, ignore=shutil.ignore_patterns(".coreach"))
    return copy


def test_learn_caches_by_digest_then_finds_the_model(example: Path, capsys) -> None:
    assert main(["workspace", "learn", str(example / "cell.toml"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "six_dof_arm (6 joints) learned" in out and out.count("\n") == 1  # two copies, one model
    cached = list((example / ".coreach").glob("six_dof_arm-*.npz"))
    assert len(cached) == 1
    assert main(["workspace", "learn", str(example / "cell.toml"), "--no-progress"]) == 0
    assert "found" in capsys.readouterr().out
    # A changed joint limit is another arm: another file, never the stale model.
    from coreach.robots.cell_config import CellConfig
    from coreach.workspace.models import cache_path, find_workspace

    text = (example / "cell.toml").read_text()
    changed = example / "changed.toml"
    changed.write_text(text.replace('ee = "tool0"', 'ee = "tool0"\nq_max = [3.1, 3.1, 2.0, 3.1, 3.1, 3.1]', 1))
    arm = CellConfig.from_toml(changed).arms[0].model
    assert find_workspace(arm) is None and cache_path(arm).parent == cached[0].parent
    assert cache_path(arm) != cached[0]


def test_learn_refuses_a_missing_cell(tmp_path: Path, capsys) -> None:
    assert main(["workspace", "learn", str(tmp_path / "none.toml")]) == 2
    assert "CELL.toml" in capsys.readouterr().err


def test_urdf_cell_hands_over_the_box_end_to_end(example: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    code = main(["run", "handover", "--config", str(example / "handover.toml"), "--out", str(out), "--no-progress"])
    summary = json.loads((out / "summary.json").read_text())
    assert code == 0 and summary["success"], summary
    assert summary["joint_limit_violations"] == 0 and summary["arm_arm_contacts"] == 0
