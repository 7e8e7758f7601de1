"""The ``coreach learn`` sub-command."""

from __future__ import annotations

import json

import numpy as np
from scipy.linalg import expm

from coreach.cli import main
from coreach.learn.demos import Demonstrations, save_demonstrations
from coreach.learn.model import LPVDSModel


def _write_demos(path) -> None:
    a = np.array([[-1.0, -2.0, 0.0], [2.0, -1.0, 0.0], [0.0, 0.0, -1.5]])
    t = np.linspace(0.0, 4.0, 120)
    starts = [np.array([0.4, 0.1, 0.3]), np.array([-0.2, 0.4, 0.2]), np.array([0.3, -0.3, -0.2])]
    pos = [np.stack([expm(a * s) @ x0 for s in t]) + [0.5, 0.0, 0.2] for x0 in starts]
    save_demonstrations(Demonstrations.from_arrays(pos, [t] * 3, attractor=[0.5, 0.0, 0.2]), path)


def test_learn_from_csv_writes_model(tmp_path, capsys) -> None:
    demos = tmp_path / "demos.csv"
    _write_demos(demos)
    out = tmp_path / "model.json"
    assert main(["learn", str(demos), "--out", str(out), "--components", "2"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["certified"] is True and summary["n_components"] == 2 and summary["dim"] == 3
    assert summary["converged"] == "3/3"
    model = LPVDSModel.load(out)
    assert model.certified and np.allclose(model.velocity([0.5, 0.0, 0.2]), 0.0, atol=1e-2)


def test_learn_lasa_with_figure(tmp_path, capsys) -> None:
    fig = tmp_path / "angle.png"
    out = tmp_path / "angle.npz"
    assert main(["learn", "--lasa", "Angle", "--out", str(out), "--figure", str(fig)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["certified"] and summary["converged"] == "7/7"
    assert fig.stat().st_size > 10_000
    assert LPVDSModel.load(out).n_components == summary["n_components"]


def test_bad_inputs_exit_2(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("demo,t,x,y\n0,0,1,1\n")
    assert main(["learn", str(bad)]) == 2
    assert "at least 2 samples" in capsys.readouterr().err
    assert main(["learn", "--lasa", "Nope"]) == 2
    assert "expected one of" in capsys.readouterr().err


def test_help_documents_formats(capsys) -> None:
    try:
        main(["learn", "--help"])
    except SystemExit as exc:
        assert exc.code == 0
    text = capsys.readouterr().out
    assert "demo,t,x,y[,z][,vx,vy[,vz]]" in text and "positions (n_demos, N, d)" in text


def test_bad_output_paths_are_refused_before_the_fit(tmp_path, capsys) -> None:
    demos = tmp_path / "demos.csv"
    _write_demos(demos)
    for argv, needle in [
        (["--out", str(tmp_path / "model.txt")], ".json or .npz"),
        (["--out", str(tmp_path)], "not a directory"),
        (["--out", str(tmp_path / "none" / "m.json")], "existing directory"),
        (["--figure", str(tmp_path / "none" / "f.png")], "--figure"),
        (["--seed", "-2"], "--seed"),
    ]:
        assert main(["learn", str(demos), *argv]) == 2
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
        assert capsys.readouterr().out == ""
