"""The study runner (coreach.study.runner): the study file, the grid, the Parquet dataset, and a
study that resumes after an interruption without redoing finished runs."""

import json
import threading
from pathlib import Path

import pytest

pytest.importorskip("dask.distributed")
pytest.importorskip("pyarrow")

from dask.distributed import Client, LocalCluster  # noqa: E402

from coreach.exceptions import ConfigurationError  # noqa: E402
from coreach.study.runner import StudyConfig, done_keys, load_study, read_rows, run_study, trials, write_row  # noqa: E402
from coreach.study.trial import ROW_FIELDS, TrialSpec  # noqa: E402

_CALLS: list[str] = []
_LOCK = threading.Lock()


def _fake_trial(spec: dict) -> dict:
    """A cheap stand-in for a simulation: records its call; seed 3 raises (a broken run)."""
    s = TrialSpec(**spec)
    with _LOCK:
        _CALLS.append(s.key)
    if s.seed == 3:
        raise RuntimeError("solver diverged")
    row = {k: None for k in ROW_FIELDS}
    row.update(spec, key=s.key, success=s.seed % 2 == 0, alignment=0.1 * s.seed, wall_time_s=0.0)
    return row


@pytest.fixture(scope="module")
def client():
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=":0") as cluster:
        with Client(cluster) as c:
            yield c


def _study(tmp_path: Path, seeds=6) -> StudyConfig:
    return StudyConfig("t", tmp_path / "out", ("throw",), ("coreach", "independent"), ("nominal", "push"), tuple(range(seeds)))


def test_an_interrupted_study_resumes_without_redoing_finished_runs(tmp_path, client):
    cfg = _study(tmp_path)
    _CALLS.clear()
    first = run_study(cfg, client=client, progress=False, trial_fn=_fake_trial, max_new_rows=9)
    assert first.ran == 9 and first.total == 24
    done = done_keys(cfg.out)
    assert len(done) == 9
    # A run killed while writing leaves only a temporary file: it is not a row.
    (cfg.out / "rows" / ".throw__nominal__coreach__000005.123.tmp").write_bytes(b"partial")
    _CALLS.clear()
    second = run_study(cfg, client=client, progress=False, trial_fn=_fake_trial)
    assert second.skipped == 9 and second.ran == 15
    assert not (set(_CALLS) & done), "a finished run was run again"
    rows = read_rows(cfg.out)
    assert sorted(r["key"] for r in rows) == sorted(t.key for t in trials(cfg))
    _CALLS.clear()
    third = run_study(cfg, client=client, progress=False, trial_fn=_fake_trial)
    assert third.ran == 0 and _CALLS == []


def test_a_failed_run_is_a_row_with_its_error(tmp_path, client):
    cfg = _study(tmp_path, seeds=4)
    result = run_study(cfg, client=client, progress=False, trial_fn=_fake_trial)
    rows = {r["key"]: r for r in read_rows(cfg.out)}
    assert result.failed == 4  # seed 3 of each (method, condition)
    bad = rows["throw__push__independent__000003"]
    assert bad["success"] is False and "solver diverged" in bad["error"]
    assert rows["throw__push__independent__000002"]["error"] is None
    assert rows["throw__push__independent__000002"]["alignment"] == pytest.approx(0.2)


def test_rows_keep_their_types_and_missing_values(tmp_path):
    row = {k: None for k in ROW_FIELDS}
    row.update(key="throw__nominal__coreach__000001", method="coreach", condition="nominal", scenario="throw", seed=1,
               success=True, arrival_spread_s=0.004)
    write_row(tmp_path, row)
    (back,) = read_rows(tmp_path)
    assert back["seed"] == 1 and back["success"] is True and back["sync_ratio"] is None
    assert back["arrival_spread_s"] == pytest.approx(0.004)


def test_conditions_apply_only_to_their_scenarios(tmp_path):
    cfg = StudyConfig("t", tmp_path, ("throw", "handover"), ("coreach",), ("nominal", "push", "three_arms"), (0, 1))
    keys = {t.key for t in trials(cfg)}
    assert "throw__push__coreach__000000" in keys
    assert "handover__push__coreach__000000" not in keys
    assert "handover__three_arms__coreach__000001" in keys
    assert "throw__three_arms__coreach__000000" not in keys
    assert len(keys) == 2 * (2 + 2)


def test_study_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[study]\nname = "x"\nout = "o"\nmethods = ["coreach", "ruckig"]\nconditions = ["nominal"]\nseeds = [5, 8]\n')
    cfg = load_study(f)
    assert cfg.out == tmp_path / "o" and cfg.seeds == (5, 6, 7) and cfg.methods == ("coreach", "ruckig")
    for text, field in (
        ('[study]\nmethods = ["pid"]\n', "study.methods"),
        ('[study]\nconditions = ["rain"]\n', "study.conditions"),
        ("[study]\nseeds = true\n", "study.seeds"),
        ("[study]\nseed = 3\n", "study.seed"),
    ):
        f.write_text(text)
        with pytest.raises(ConfigurationError, match=field):
            load_study(f)


def test_cli_refuses_a_bad_study_file_in_one_line(tmp_path, capsys):
    from coreach.cli import main

    f = tmp_path / "s.toml"
    f.write_text('[study]\nmethods = ["pid"]\n')
    assert main(["study", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "study.methods" in err
    assert main(["study", str(tmp_path / "missing.toml")]) == 2


def test_cli_report_only_writes_the_report_from_the_rows(tmp_path, capsys):
    from coreach.cli import main

    f = tmp_path / "s.toml"
    f.write_text('[study]\nname = "x"\nout = "o"\n')
    row = {k: None for k in ROW_FIELDS}
    row.update(key="throw__nominal__coreach__000000", method="coreach", condition="nominal", scenario="throw", seed=0,
               success=True, alignment=0.3, arrival_spread_s=0.002, min_arm_distance_m=0.3)
    write_row(tmp_path / "o", row)
    assert main(["study", str(f), "--report-only"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["rows"] == 1 and (tmp_path / "o" / "report.md").is_file()
