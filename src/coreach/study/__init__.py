"""Studies: grids of methods x conditions x seeds, run on Dask, written to Parquet (issue 13).

- :mod:`coreach.study.conditions`: the perturbations a method is judged under.
- :mod:`coreach.study.trial`: one run (method, condition, scenario, seed) -> one summary row.
- :mod:`coreach.study.runner`: the study file (TOML), the Dask grid, the Parquet dataset.
- :mod:`coreach.study.report`: report.md (a table per metric, Wilson 95 % intervals) and plots.
"""

from coreach.study.conditions import CONDITIONS, Condition
from coreach.study.report import wilson_interval, write_report
from coreach.study.runner import StudyConfig, load_study, run_study
from coreach.study.trial import ROW_FIELDS, TrialSpec, run_trial

__all__ = [
    "CONDITIONS",
    "Condition",
    "ROW_FIELDS",
    "StudyConfig",
    "TrialSpec",
    "load_study",
    "run_study",
    "run_trial",
    "wilson_interval",
    "write_report",
]
