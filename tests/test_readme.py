"""The README's Python examples run as written and do what they say."""

import pathlib
import re

import numpy as np
import pytest

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def _run(index: int) -> dict:
    namespace: dict = {}
    exec(compile(BLOCKS[index], f"README block {index}", "exec"), namespace)
    return namespace


def test_control_loop_example_converges(capsys: pytest.CaptureFixture[str]) -> None:
    ns = _run(0)
    assert np.linalg.norm(ns["p_ee"] - ns["out"].virtual_position, axis=1).max() < 1e-6
    assert ns["out"].gamma > 0.9
    assert "gamma" in capsys.readouterr().out


def test_intercept_example_finds_a_feasible_point(capsys: pytest.CaptureFixture[str]) -> None:
    ns = _run(2)
    assert ns["result"].status.name == "FEASIBLE"
    assert 0.3 < ns["result"].t_intercept < 0.6
    assert "FEASIBLE" in capsys.readouterr().out


def test_arm_state_filter_example_sees_the_command_not_the_servo_lag(capsys: pytest.CaptureFixture[str]) -> None:
    ns = _run(1)
    # The servo's 4 mm lag behind the command is hidden from the planner (within dt / tau of it).
    assert 0.0035 < np.abs(ns["p"] - ns["p_measured"]).max() < 0.0041
    assert "mm ahead" in capsys.readouterr().out
