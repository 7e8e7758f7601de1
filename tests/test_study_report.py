"""Study report (coreach.study.report): Wilson intervals, cells, report.md and plots."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from coreach.exceptions import InvalidInputError
from coreach.study.report import cells, wilson_interval, write_report
from coreach.study.trial import ROW_FIELDS


def test_wilson_matches_the_textbook_values():
    lo, hi = wilson_interval(9, 10)
    assert lo == pytest.approx(0.5958, abs=1e-4) and hi == pytest.approx(0.9821, abs=1e-4)
    lo, hi = wilson_interval(0, 20)
    assert lo == 0.0 and hi == pytest.approx(0.1611, abs=1e-4)


@given(st.integers(1, 2000), st.data())
def test_wilson_contains_the_rate_and_narrows_with_n(n, data):
    k = data.draw(st.integers(0, n))
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n + 1e-12 and k / n - 1e-12 <= hi <= 1.0
    lo4, hi4 = wilson_interval(4 * k, 4 * n)
    assert hi4 - lo4 < hi - lo + 1e-12


def test_wilson_rejects_bad_counts():
    with pytest.raises(InvalidInputError, match="n"):
        wilson_interval(0, 0)
    with pytest.raises(InvalidInputError, match="successes"):
        wilson_interval(5, 4)


def _row(method, seed, success, spread=None, align=None, error=None):
    r = {k: None for k in ROW_FIELDS}
    r.update(key=f"throw__push__{method}__{seed:06d}", method=method, condition="push", scenario="throw", seed=seed,
             success=success, arrival_spread_s=spread, alignment=align, error=error, sync_ratio=0.1 if success else None,
             min_arm_distance_m=0.3, joint_limit_violations=0, arm_arm_contacts=0)
    return r


def test_cells_count_failures_and_skip_missing_figures():
    rows = [_row("coreach", i, True, 0.002 * i, 0.5) for i in range(4)] + [_row("ruckig", 0, False, error="boom")]
    cs = {c["method"]: c for c in cells(rows)}
    assert cs["coreach"]["n"] == 4 and cs["coreach"]["success_rate"] == 1.0
    assert cs["coreach"]["median_arrival_spread_s"] == pytest.approx(0.003)
    assert cs["ruckig"]["success_rate"] == 0.0 and cs["ruckig"]["errors"] == 1
    assert cs["ruckig"]["median_alignment"] is None
    lo, hi = cs["ruckig"]["ci95"]
    assert lo == 0.0 and 0.0 < hi < 1.0 and not math.isnan(hi)


def test_report_has_a_table_per_metric_and_the_plots(tmp_path):
    rows = [_row("coreach", i, i % 3 != 0, 0.002, 0.5) for i in range(9)] + [_row("ruckig", i, False) for i in range(3)]
    files = write_report(rows, tmp_path, "t")
    md = (tmp_path / "report.md").read_text()
    for title in ("success rate", "arrival spread", "synchrony ratio", "alignment", "min arm distance"):
        assert title in md
    assert "0.67 [" in md  # 6 of 9 with its interval
    names = {f.name for f in files}
    assert {"success_throw.png", "arrival_spread_s_throw.png", "alignment_throw.png", "min_arm_distance_m_throw.png"} <= names
    assert all(f.stat().st_size > 1000 for f in files)
