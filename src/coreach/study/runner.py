"""The study file, the grid on Dask and the Parquet dataset of its rows (issue 13).

A study TOML::

    [study]
    name = "baselines"
    out = "study_out"               # the dataset and the report, relative to this file
    scenarios = ["throw", "handover"]
    methods = ["coreach", "independent", "ruckig", "vo_gamma0", "vo_gamma1"]
    conditions = ["nominal", "push", "servo_lag", "mocap_noise", "wrong_drag", "three_arms"]
    seeds = 100                     # seeds 0..99; or [first, last + 1]

Every (scenario, condition, method, seed) whose condition applies to the scenario is a trial
(:func:`coreach.study.trial.run_trial`), run on a Dask cluster: by default a ``LocalCluster`` of
one single-threaded worker process per core; with ``scheduler="tcp://HOST:PORT"`` an existing
cluster, whose workers need only ``pip install coreach[study]``. Each finished trial is written
at once as one Parquet file ``OUT/rows/KEY.parquet`` (written to a temporary name, then renamed:
a killed study leaves no half row). A rerun skips every key already there, so an interrupted
study resumes where it stopped; a failed trial is a row with its ``error``, and stays done.
"""

from __future__ import annotations

import logging
import os
import time
import tomllib
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from coreach.exceptions import ConfigurationError
from coreach.study.conditions import CONDITIONS
from coreach.study.trial import ROW_FIELDS, TrialSpec, run_trial

__all__ = ["StudyConfig", "StudyResult", "load_study", "read_rows", "run_study", "trials", "done_keys"]

_log = logging.getLogger(__name__)

_SCENARIOS = ("throw", "handover")


@dataclass(frozen=True)
class StudyConfig:
    """A study: which trials, and where they go.

    Attributes:
        name: Title of the report.
        out: Directory of the dataset (``rows/``) and the report.
        scenarios: ``throw`` and/or ``handover``.
        methods: Planning methods (``coreach.baselines.METHODS``).
        conditions: Condition names (``coreach.study.conditions.CONDITIONS``).
        seeds: The seeds of every cell.
    """

    name: str
    out: Path
    scenarios: tuple[str, ...]
    methods: tuple[str, ...]
    conditions: tuple[str, ...]
    seeds: tuple[int, ...]

    def __post_init__(self) -> None:
        from coreach.baselines import METHODS

        for field, values, allowed in (
            ("study.scenarios", self.scenarios, _SCENARIOS),
            ("study.methods", self.methods, METHODS),
            ("study.conditions", self.conditions, tuple(CONDITIONS)),
        ):
            if not values or any(v not in allowed for v in values) or len(set(values)) != len(values):
                raise ConfigurationError(field, list(values), f"a non-empty list of distinct names from {list(allowed)}")
        if not self.seeds or any(s < 0 for s in self.seeds):
            raise ConfigurationError("study.seeds", list(self.seeds), "at least one seed, all >= 0")


def _seeds(value: Any) -> tuple[int, ...]:
    if isinstance(value, bool):
        raise ConfigurationError("study.seeds", value, "a count N (seeds 0..N-1) or [first, stop]")
    if isinstance(value, int):
        return tuple(range(value))
    if isinstance(value, list) and len(value) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        return tuple(range(value[0], value[1]))
    raise ConfigurationError("study.seeds", value, "a count N (seeds 0..N-1) or [first, stop]")


def load_study(path: str | Path, out: str | Path | None = None) -> StudyConfig:
    """Read a study TOML (see the module docstring); ``out`` overrides ``[study] out``.

    Raises:
        ConfigurationError: Unreadable file, bad TOML, an unknown key or a bad value.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except OSError as exc:
        raise ConfigurationError(str(path), exc.strerror or str(exc), "a readable study TOML file") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(str(path), str(exc), "valid TOML") from exc
    table = doc.get("study")
    if not isinstance(table, dict) or set(doc) != {"study"}:
        raise ConfigurationError(str(path), sorted(doc), "one [study] table")
    known = {"name", "out", "scenarios", "methods", "conditions", "seeds"}
    for key in table:
        if key not in known:
            raise ConfigurationError(f"study.{key}", table[key], f"one of the keys {sorted(known)}")
    for key in ("scenarios", "methods", "conditions"):
        if key in table and not (isinstance(table[key], list) and all(isinstance(v, str) for v in table[key])):
            raise ConfigurationError(f"study.{key}", table[key], "a list of names")
    out_dir = Path(out) if out is not None else path.parent / str(table.get("out", path.stem))
    return StudyConfig(
        name=str(table.get("name", path.stem)),
        out=out_dir,
        scenarios=tuple(table.get("scenarios", ["throw"])),
        methods=tuple(table.get("methods", ["coreach"])),
        conditions=tuple(table.get("conditions", ["nominal"])),
        seeds=_seeds(table.get("seeds", 10)),
    )


def trials(cfg: StudyConfig) -> list[TrialSpec]:
    """Every trial of the study, a condition only with the scenarios it applies to."""
    return [
        TrialSpec(method, condition, scenario, seed)
        for scenario in cfg.scenarios
        for condition in cfg.conditions
        if scenario in CONDITIONS[condition].scenarios
        for method in cfg.methods
        for seed in cfg.seeds
    ]


def _rows_dir(out: Path) -> Path:
    return Path(out) / "rows"


def done_keys(out: str | Path) -> set[str]:
    """Keys of the rows already in the dataset (complete files only)."""
    d = _rows_dir(Path(out))
    if not d.is_dir():
        return set()
    return {p.name[: -len(".parquet")] for p in d.iterdir() if p.name.endswith(".parquet") and not p.name.startswith(".")}


def _schema() -> Any:
    import pyarrow as pa

    types = {"string": pa.string(), "int64": pa.int64(), "float64": pa.float64(), "bool": pa.bool_()}
    return pa.schema([(k, types[v]) for k, v in ROW_FIELDS.items()])


def write_row(out: str | Path, row: dict[str, Any]) -> Path:
    """Write one row as ``OUT/rows/KEY.parquet`` (temporary name, then an atomic rename)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    d = _rows_dir(Path(out))
    d.mkdir(parents=True, exist_ok=True)
    table = pa.Table.from_pylist([{k: row.get(k) for k in ROW_FIELDS}], schema=_schema())
    final = d / f"{row['key']}.parquet"
    tmp = d / f".{row['key']}.{os.getpid()}.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, final)
    return final


def read_rows(out: str | Path) -> list[dict[str, Any]]:
    """Every row of the dataset, sorted by key."""
    import pyarrow.parquet as pq

    d = _rows_dir(Path(out))
    files = sorted(p for p in d.glob("*.parquet") if not p.name.startswith(".")) if d.is_dir() else []
    if not files:
        return []
    import pyarrow as pa

    table = pa.concat_tables([pq.read_table(f, schema=_schema()) for f in files])
    return sorted(table.to_pylist(), key=lambda r: r["key"])


@dataclass(frozen=True)
class StudyResult:
    """What :func:`run_study` did: trials in the grid, skipped (already done), run now, failed
    now (rows with an error), wall time [s], and the dataset directory."""

    total: int
    skipped: int
    ran: int
    failed: int
    wall_s: float
    out: Path


def _error_row(spec: TrialSpec, exc: BaseException) -> dict[str, Any]:
    row: dict[str, Any] = {k: None for k in ROW_FIELDS}
    row.update(asdict(spec), key=spec.key, success=False, error=f"{type(exc).__name__}: {exc}")
    return row


def _client(scheduler: str | None, n_workers: int | None) -> tuple[Any, Any]:
    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        return Client(scheduler), None
    n = n_workers or os.cpu_count() or 1
    # One single-threaded process per core: a trial is CPU-bound Python (the GIL).
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0")
    return Client(cluster), cluster


def run_study(
    cfg: StudyConfig,
    *,
    scheduler: str | None = None,
    n_workers: int | None = None,
    client: Any = None,
    progress: bool = True,
    trial_fn: Callable[[dict[str, Any]], dict[str, Any]] = run_trial,
    max_new_rows: int | None = None,
    stop_after_s: float | None = None,
    specs: Iterable[TrialSpec] | None = None,
) -> StudyResult:
    """Run the trials of ``cfg`` not yet in its dataset, writing each row as it finishes.

    Args:
        cfg: The study.
        scheduler: ``tcp://HOST:PORT`` of a running Dask scheduler; None: a ``LocalCluster``.
        n_workers: Worker processes of the local cluster (default: every core).
        client: An existing ``dask.distributed.Client`` (then ``scheduler``/``n_workers`` are
            not used and the client is left open).
        progress: A tqdm progress bar with the ETA on stderr.
        trial_fn: The function run per trial (a spec dict -> a row); for tests.
        max_new_rows: Stop after writing this many rows (the rest stay to do: an interruption).
        stop_after_s: Stop (cancel what has not finished) once this much wall time [s] has
            passed; the rerun does the rest.
        specs: The trials (default: :func:`trials` of ``cfg``).
    """
    from dask.distributed import as_completed

    t0 = time.perf_counter()
    grid = list(specs) if specs is not None else trials(cfg)
    done = done_keys(cfg.out)
    todo = [s for s in grid if s.key not in done]
    result = dict(total=len(grid), skipped=len(grid) - len(todo), ran=0, failed=0)
    _log.info("study %s: %d trials, %d done, %d to run", cfg.name, len(grid), result["skipped"], len(todo))
    if todo:
        own = client is None
        cluster = None
        if own:
            client, cluster = _client(scheduler, n_workers)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(grid), initial=result["skipped"], desc=cfg.name, unit="run", smoothing=0.05)
        by_key = {s.key: s for s in todo}
        try:
            futures = client.map(trial_fn, [asdict(s) for s in todo], key=[f"trial-{s.key}" for s in todo], pure=False)
            owner = {f.key: by_key[f.key[len("trial-"):]] for f in futures}
            for fut in as_completed(futures):
                spec = owner[fut.key]
                try:
                    row = fut.result()
                except Exception as exc:  # a worker died or the function raised: still a row
                    row = _error_row(spec, exc)
                write_row(cfg.out, row)
                result["ran"] += 1
                result["failed"] += row.get("error") is not None
                if bar is not None:
                    bar.update(1)
                late = stop_after_s is not None and time.perf_counter() - t0 > stop_after_s
                if late or (max_new_rows is not None and result["ran"] >= max_new_rows):
                    client.cancel(futures)
                    break
        finally:
            if bar is not None:
                bar.close()
            if own:
                client.close()
                if cluster is not None:
                    cluster.close()
    return StudyResult(wall_s=time.perf_counter() - t0, out=Path(cfg.out), **result)
