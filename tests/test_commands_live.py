"""``coreach live`` and ``coreach virtual-cell`` refuse bad input before any work: exit 2, one line
on stderr naming the option, nothing built (no stages, no sockets, no output directory)."""

from __future__ import annotations

import pytest

import coreach.live.runner
import coreach.live.virtual_cell
from coreach.cli import main
from coreach.robots.cell_config import default_cell_path

CELL = str(default_cell_path())
OK = ["--robot", "udp://127.0.0.1:15500", "--mocap", "udp://127.0.0.1:15600"]


@pytest.fixture(autouse=True)
def _nothing_runs(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("work started although the input was bad")

    monkeypatch.setattr(coreach.live.runner, "run_live", refuse)
    monkeypatch.setattr(coreach.live.virtual_cell.VirtualCell, "__init__", refuse)


def _refused(capsys, argv, *needles):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["live", CELL, "--robot", "tcp://127.0.0.1:1", "--mocap", "udp://127.0.0.1:2"], "--robot"),
        (
            ["live", CELL, "--robot", "udp://127.0.0.1", "--mocap", "udp://127.0.0.1:2"],
            "port is required",
        ),
        (["live", CELL, "--robot", "udp://127.0.0.1:1", "--mocap", "vrpn://h"], "--mocap"),
        (["live", CELL, "--robot", "udp://127.0.0.1:1", "--mocap", "udp://h:99999"], "--mocap"),
        (["live", "missing.toml", *OK], "CELL.toml"),
        (["live", CELL, *OK, "--max-object-age", "-1"], "--max-object-age"),
        (["live", CELL, *OK, "--max-state-age", "2", "--robot-timeout", "1"], "--robot-timeout"),
        (["live", CELL, *OK, "--realtime-priority", "100"], "--realtime-priority"),
        (["live", CELL, *OK, "--cpus", "a,b"], "--cpus"),
        (["live", CELL, *OK, "--body-id", "-3"], "--body-id"),
        (["live", CELL, *OK, "--task", "perturb"], "--task"),
        (["live", CELL, *OK, "--intake-margin", "-1"], "--intake-margin"),
        (["live", CELL, *OK, "--intake-margin", "never"], "--intake-margin"),
        (["live", CELL, "--mocap", "udp://h:1"], "--robot"),
        (["virtual-cell", CELL], "--scenario"),
        (["virtual-cell", CELL, "--scenario", "perturb"], "--scenario"),
        (["virtual-cell", "missing.toml", "--scenario", "throw"], "CELL.toml"),
        (["virtual-cell", CELL, "--scenario", "throw", "--robot-port", "70000"], "--robot-port"),
        (["virtual-cell", CELL, "--scenario", "throw", "--seed", "-1"], "--seed"),
        (["virtual-cell", CELL, "--scenario", "throw", "--fault", "loss=3"], "fault.loss"),
        (["virtual-cell", CELL, "--scenario", "throw", "--fault", "bogus=1"], "--fault"),
        (
            ["virtual-cell", CELL, "--scenario", "throw", "--object-trajectory", "none.csv"],
            "--object-trajectory",
        ),
        (
            ["virtual-cell", CELL, "--scenario", "throw", "--natnet-version", "2.9"],
            "--natnet-version",
        ),
    ],
)
def test_bad_arguments_exit_2_naming_the_option(capsys, argv, needle):
    _refused(capsys, argv, needle)


def test_existing_outputs_are_refused(capsys, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    _refused(capsys, ["live", CELL, *OK, "--out", str(out)], "--out", "--overwrite")
    summary = tmp_path / "s.json"
    summary.write_text("{}")
    _refused(
        capsys,
        ["virtual-cell", CELL, "--scenario", "throw", "--summary", str(summary)],
        "--summary",
    )


def test_a_bad_cell_file_names_the_key(capsys, tmp_path):
    bad = tmp_path / "cell.toml"
    bad.write_text("[[arm]]\nname = 3\n")
    code = main(["live", str(bad), *OK])
    assert code == 2
    assert "cell.toml" in capsys.readouterr().err


@pytest.mark.parametrize(("text", "expected"), [("off", None), ("OFF", None), ("0", 0.0), ("1.5", 1.5e-3)])
def test_the_intake_margin_is_milliseconds_or_off(monkeypatch, text, expected):
    seen = {}

    def capture(cell, options, cfg, out_dir=None):
        seen["margin"] = options.intake_margin_s
        return 0, {}

    monkeypatch.setattr(coreach.live.runner, "run_live", capture)
    assert main(["live", CELL, *OK, "--intake-margin", text]) == 0
    assert seen["margin"] == expected


def test_the_intake_margin_default_is_the_loops():
    from coreach.commands.live import INTAKE_MARGIN_DEFAULT_MS, _intake_margin
    from coreach.loop import LoopConfig

    assert _intake_margin(INTAKE_MARGIN_DEFAULT_MS) == LoopConfig.intake_margin_s
