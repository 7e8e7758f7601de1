"""The command line refuses bad input before it runs: exit 2, one line on stderr, no traceback.

Exit codes: 0 success, 1 the experiment ran and failed, 2 a bad argument or input file. Each
refused case also checks that nothing ran: no output directory was created and the simulation
entry point was not called.
"""

from __future__ import annotations

import inspect
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import coreach.sim.scenarios
from coreach.cli import main
from coreach.commands.arguments import MAX_SEED
from coreach.sim.trajectory_file import load_trajectory_csv, write_trajectory_csv

SHORT = "[control]\nduration_s = 0.05\n"  # a throw this short runs in seconds and fails (exit 1)


def _no_simulation(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError("the simulation started although the input was bad")

    monkeypatch.setattr(coreach.sim.scenarios, "run_scenario", refuse)


def _refused(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str) -> str:
    """Run ``main(argv)``, expect exit 2 and one stderr line holding every needle."""
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 2, captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def fake_run(monkeypatch: pytest.MonkeyPatch) -> list[dict]:
    """Replace the simulation with a recorder: the CLI's checks passed if it is called."""
    calls: list[dict] = []

    def record(name, **kwargs):
        calls.append(dict(kwargs, name=name))
        return {"success": True, "scenario": name}

    monkeypatch.setattr(coreach.sim.scenarios, "run_scenario", record)
    return calls


# --------------------------------------------------------------------------------- seeds
@pytest.mark.parametrize("command", [["run", "throw"], ["demo"], ["learn", "--lasa", "Angle"]])
@pytest.mark.parametrize("value", ["-1", "1.5", "abc", str(MAX_SEED + 1)])
def test_a_negative_or_non_integer_seed_is_refused(tmp_path, capsys, monkeypatch, command, value):
    _no_simulation(monkeypatch)
    out = tmp_path / "out"
    argv = [*command, f"--seed={value}"] + (["--out", str(out)] if command[0] != "learn" else [])
    _refused(capsys, argv, "--seed", repr(value))
    assert not out.exists()


def test_the_largest_seed_is_accepted(tmp_path, fake_run):
    assert main(["run", "throw", "--seed", str(MAX_SEED), "--out", str(tmp_path / "o")]) == 0
    assert fake_run[0]["seed"] == MAX_SEED


# --------------------------------------------------------------------------------- --out
def test_out_naming_an_existing_file_is_refused(tmp_path, capsys, monkeypatch):
    _no_simulation(monkeypatch)
    target = tmp_path / "results.txt"
    target.write_text("mine\n")
    _refused(capsys, ["run", "throw", "--out", str(target)], "--out", str(target), "not an existing file")
    assert target.read_text() == "mine\n"


def test_out_under_a_file_is_refused(tmp_path, capsys, monkeypatch):
    _no_simulation(monkeypatch)
    (tmp_path / "f").write_text("")
    _refused(capsys, ["run", "throw", "--out", str(tmp_path / "f" / "run")], "--out", "is a file")


def test_an_existing_run_directory_is_refused_without_overwrite(tmp_path, capsys, monkeypatch):
    _no_simulation(monkeypatch)
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text("{}\n")
    _refused(capsys, ["run", "throw", "--out", str(out)], "--out", str(out), "--overwrite")
    _refused(capsys, ["demo", "--out", str(out)], "--out", "--overwrite")
    assert (out / "summary.json").read_text() == "{}\n"


def test_an_empty_existing_directory_is_accepted(tmp_path, fake_run):
    (tmp_path / "run").mkdir()
    assert main(["run", "throw", "--out", str(tmp_path / "run")]) == 0
    assert fake_run[0]["out_dir"] == tmp_path / "run"


def test_with_overwrite_a_previous_run_is_replaced_and_a_failed_run_exits_1(tmp_path, capsys):
    config = tmp_path / "short.toml"
    config.write_text(SHORT)
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text('{"previous": true}\n')
    code = main(["run", "throw", "--config", str(config), "--out", str(out), "--overwrite", "--no-progress"])
    assert code == 1  # it ran; 0.05 s is too short to intercept: "ran and failed"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "throw" and summary["success"] is False
    assert "Traceback" not in capsys.readouterr().err


def test_the_demo_replaces_its_own_default_directory(tmp_path, monkeypatch, fake_run):
    # make demo runs twice in a row: the default runs/demo-throw is the demo's own.
    monkeypatch.chdir(tmp_path)
    default = tmp_path / "runs" / "demo-throw"
    default.mkdir(parents=True)
    (default / "summary.json").write_text("{}\n")
    assert main(["demo"]) == 0
    assert main(["demo"]) == 0
    assert [Path(c["out_dir"]) for c in fake_run] == [Path("runs/demo-throw")] * 2


# --------------------------------------------------------------------------------- config tables
def _cell_with(text: str) -> str:
    return '[[arm]]\nname = "a"\nmodel = "lbr_iiwa_14_r820"\nposition = [0.0, 0.5, 0.0]\n' + text


@pytest.mark.parametrize(
    "toml, cell, needle",
    [
        ("[control]\nrate_hz = 'fast'\n", None, "scenario.toml:2: control.rate_hz"),
        ("[mocap]\nlatency_s = true\n", None, "scenario.toml:2: mocap.latency_s"),
        ("[person]\nspeed_min = [0.5]\n", None, "scenario.toml:2: person.speed_min"),
        ("[object]\nmass = 'heavy'\n", None, "scenario.toml:2: object.mass"),
        ("[planner]\ncoordination = 3\n", None, "scenario.toml:2: planner.coordination"),
        ("[planner]\nvo_stiffness = -1.0\n", None, "scenario.toml:2: planner.vo_stiffness"),
        ("[intercept]\nhorizon = 'long'\n", None, "scenario.toml:2: intercept.horizon"),
        ("[ik]\norientation_cost = 'high'\n", None, "scenario.toml:2: ik.orientation_cost"),
        ("[cell]\nfile = 'cell.toml'\n", _cell_with("yaw_deg = 'left'\n"), "cell.toml:5: arm[0].yaw_deg"),
        ("[cell]\nfile = 'cell.toml'\n", "[cell]\ntimestep = 'x'\n" + _cell_with(""), "cell.toml:2: cell.timestep"),
        ("[control]\nik = mink\n", None, "scenario.toml, line 2, column 6"),
    ],
)
def test_a_wrongly_typed_value_in_any_table_is_refused_naming_file_and_key(tmp_path, capsys, monkeypatch, toml, cell, needle):
    _no_simulation(monkeypatch)
    (tmp_path / "scenario.toml").write_text(toml)
    if cell is not None:
        (tmp_path / "cell.toml").write_text(cell)
    out = tmp_path / "out"
    _refused(capsys, ["run", "throw", "--config", str(tmp_path / "scenario.toml"), "--out", str(out)], needle)
    assert not out.exists()


# --------------------------------------------------------------------------------- missing files
def test_missing_input_files_are_refused_naming_them(tmp_path, capsys, monkeypatch):
    _no_simulation(monkeypatch)
    out = tmp_path / "out"
    missing = tmp_path / "nope"
    _refused(capsys, ["run", "throw", "--config", f"{missing}.toml", "--out", str(out)], "--config", f"{missing}.toml")
    _refused(capsys, ["run", "throw", "--object-trajectory", f"{missing}.csv", "--out", str(out)],
             "--object-trajectory", f"{missing}.csv")
    (tmp_path / "s.toml").write_text("[cell]\nfile = 'gone.toml'\n")
    _refused(capsys, ["run", "throw", "--config", str(tmp_path / "s.toml"), "--out", str(out)], "cell.file", "gone.toml")
    _refused(capsys, ["learn", f"{missing}.csv"], "DEMOS", f"{missing}.csv")
    _refused(capsys, ["run", "throw", "--config", str(tmp_path), "--out", str(out)], "--config", "not a directory")
    assert not out.exists()


# --------------------------------------------------------------------------------- byte-order marks
BOM = b"\xef\xbb\xbf"


def test_a_byte_order_mark_is_accepted_in_the_config_and_the_trajectory(tmp_path, fake_run):
    config = tmp_path / "scenario.toml"
    config.write_bytes(BOM + b"[control]\nrate_hz = 250.0\n")
    traj = tmp_path / "throw.csv"
    traj.write_bytes(BOM + b"t,px,py,pz,qw,qx,qy,qz\n0,2.5,0,0.4,1,0,0,0\n0.5,0.6,0,0.5,1,0,0,0\n")
    argv = ["run", "throw", "--config", str(config), "--object-trajectory", str(traj), "--out", str(tmp_path / "o")]
    assert main(argv) == 0
    call = fake_run[0]
    assert call["config"].control.rate_hz == 250.0
    assert call["object_trajectory"].positions[1].tolist() == [0.6, 0.0, 0.5]


def test_a_byte_order_mark_is_accepted_in_learning_demonstrations(tmp_path, capsys):
    t = np.linspace(0.0, 2.0, 60)
    rows = ["demo,t,x,y"]
    for d, (x0, y0) in enumerate([(1.0, 0.5), (0.8, -0.6), (-0.7, 0.9)]):
        rows += [f"{d},{s},{x0 * np.exp(-2 * s)},{y0 * np.exp(-2 * s)}" for s in t]
    path = tmp_path / "demos.csv"
    path.write_bytes(BOM + ("\n".join(rows) + "\n").encode())
    assert main(["learn", str(path), "--components", "1", "--gain", "0"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_trajectories"] == 3 and summary["certified"]


# --------------------------------------------------------------------------------- --export-trajectory
def test_export_trajectory_targets_are_checked_up_front(tmp_path, capsys, monkeypatch):
    _no_simulation(monkeypatch)
    out = tmp_path / "out"
    base = ["run", "throw", "--out", str(out), "--export-trajectory"]
    _refused(capsys, [*base, str(tmp_path)], "--export-trajectory", "not a directory")
    _refused(capsys, [*base, str(tmp_path / "no" / "path.csv")], "--export-trajectory", "existing directory")
    (tmp_path / "path.csv").write_text("keep\n")
    _refused(capsys, [*base, str(tmp_path / "path.csv")], "--export-trajectory", "--overwrite")
    assert (tmp_path / "path.csv").read_text() == "keep\n"
    assert not out.exists()


def test_export_trajectory_is_passed_to_the_run(tmp_path, fake_run):
    target = tmp_path / "path.csv"
    assert main(["run", "throw", "--out", str(tmp_path / "o"), "--export-trajectory", str(target)]) == 0
    assert fake_run[0]["export_trajectory"] == target
    target.write_text("old\n")
    assert main(["run", "throw", "--out", str(tmp_path / "o2"), "--export-trajectory", str(target), "--overwrite"]) == 0
    assert fake_run[1]["export_trajectory"] == target
    assert main(["run", "throw", "--out", str(tmp_path / "o3")]) == 0
    assert "export_trajectory" not in fake_run[2]


@pytest.mark.skipif(
    "export_trajectory" not in inspect.signature(coreach.sim.scenarios.run_scenario).parameters,
    reason="run_scenario(export_trajectory=) not there yet",
)
def test_an_exported_run_reads_back_as_the_logged_object_path(tmp_path):
    import csv

    config = tmp_path / "short.toml"
    config.write_text(SHORT)
    target = tmp_path / "path.csv"
    out = tmp_path / "o"
    code = main(["run", "throw", "--config", str(config), "--out", str(out), "--export-trajectory", str(target), "--no-progress"])
    assert code in (0, 1)
    traj = load_trajectory_csv(target)
    assert traj.duration >= 0.04
    with (out / "log.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    for row in rows[:: max(1, len(rows) // 10)]:
        p, _ = traj.pose(float(row["t"]))
        logged = [float(row[f"obj_p{a}"]) for a in "xyz"]
        assert np.linalg.norm(p - logged) <= 1e-3
    again = load_trajectory_csv(write_trajectory_csv(tmp_path / "again.csv", traj.times, traj.positions, traj.orientations))
    np.testing.assert_array_equal(again.positions, traj.positions)


# --------------------------------------------------------------------------------- argparse and processes
@pytest.mark.parametrize(
    "argv, needle",
    [
        (["run", "juggle"], "invalid choice: 'juggle'"),
        (["run", "throw", "--sed", "3"], "unrecognized arguments: --sed"),
        (["run"], "the following arguments are required: scenario"),
        (["learn"], "one of the arguments"),
    ],
)
def test_argparse_errors_are_one_line_with_exit_2(capsys, argv, needle):
    _refused(capsys, argv, needle, "--help")


@pytest.mark.parametrize(
    "args, toml, needle",
    [
        (["--seed", "-1"], None, "--seed"),
        (["--out", "{tmp}/file.txt"], None, "--out"),
        (["--config", "{tmp}/s.toml"], "[planner]\ncoordination = 3\n", "planner.coordination"),
    ],
)
def test_the_process_exits_2_without_a_traceback(tmp_path, args, toml, needle):
    (tmp_path / "file.txt").write_text("")
    if toml is not None:
        (tmp_path / "s.toml").write_text(toml)
    argv = [a.format(tmp=tmp_path) for a in args]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    proc = subprocess.run(
        [sys.executable, "-m", "coreach.cli", "run", "throw", *argv],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and needle in proc.stderr
    assert proc.stdout == "" and not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "argv, toml, unloaded",
    [
        (["run", "throw", "--seed", "-1"], None, "mujoco"),
        (["run", "throw", "--config", "s.toml"], "[planner]\ncoordination = 3\n", "mujoco"),
        (["run", "throw", "--config", "s.toml"], "[object]\nmass = 'heavy'\n", "mujoco"),
        (["learn", "nope.csv"], None, "coreach.learn.fit"),
    ],
)
def test_bad_input_is_refused_before_the_simulator_or_solver_is_loaded(tmp_path, argv, toml, unloaded):
    # A fresh interpreter: what the command imported before refusing is what it loaded for it.
    if toml is not None:
        (tmp_path / "s.toml").write_text(toml)
    code = (
        "import sys\nfrom coreach.cli import main\n"
        f"rc = main({argv + ['--out', 'out'] if argv[0] == 'run' else argv!r})\n"
        f"print(rc, {unloaded!r} in sys.modules)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.stdout.split() == ["2", "False"], proc.stderr
    assert not (tmp_path / "out").exists()


def test_video_targets_are_checked_up_front(tmp_path, capsys, monkeypatch):
    _no_simulation(monkeypatch)
    out = tmp_path / "out"
    (tmp_path / "old.mp4").write_bytes(b"")
    _refused(capsys, ["run", "throw", "--out", str(out), "--video", str(tmp_path / "old.mp4")], "--video", "--overwrite")
    _refused(capsys, ["run", "throw", "--out", str(out), "--video", str(tmp_path)], "--video", "not a directory")
    _refused(capsys, ["run", "throw", "--out", str(out), "--video", str(tmp_path / "old.mp4" / "v.mp4")], "--video", "is a file")
    assert not out.exists()


def test_a_video_inside_the_new_output_directory_is_accepted(tmp_path, fake_run):
    out = tmp_path / "out"
    assert main(["run", "throw", "--out", str(out), "--video", str(out / "throw.mp4")]) == 0
    assert fake_run[0]["video"] == out / "throw.mp4"
