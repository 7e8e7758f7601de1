"""Cost of one IK tick (``MultiArmIK.solve_chained``), two arms of the default cell.

Usage: python benchmarks/bench_ik.py [--json] [--ticks N] [--rounds R] [--old PATH] [--per-tick | --first | --calls]

The workload is a fixed, seeded sequence of end-effector targets: a smooth joint-space sweep of
both arms (reachable targets, moving), then both hands driven towards one shared point between
the arms, so that the collision rows take part. Each implementation is timed on the same targets
with the scenario defaults of ``IKConfig`` (orientation cost 1, speed scale 0.8), chained from
its previous command as the closed loop does. The peer measured in the same process is a bare
``mujoco.mj_step`` of the simulated cell (arms, hands, table), so the ratio
``ik_tick_over_physics_step`` is less sensitive to the load of the machine than the absolute
figure.

``--per-tick`` (with ``--old``) alternates the implementations tick by tick instead of round by
round, each chained on its own commands, and reports the thread CPU time per tick over all ticks
and apart for the sweep (no collision rows) and the approach (collision rows); on a loaded
machine this is the figure that resolves a few per cent. Each tick also times the same-process
peers, a bare ``mj_step`` of the simulated cell and the IK model's ``mj_kinematics`` plus
``mj_comPos`` (what ``mink.Configuration.update`` runs), so that each implementation's tick is
also given in those units (``*_over_mj_step``, ``*_over_fk``). It also checks that every
implementation ends each round at the same command, to the bit.

``--first`` times the first solve of a run instead: per round a new IK (its ``prepare(dt)``
called when it has one, as the planning stage does before the clock starts), its first
``solve`` from joint angles near home (the measured angles of a run's first planning tick), the
same solve repeated at once, and the chained solves after it, thread CPU each, alternated
between the implementations round by round; ``first_over_chained`` is the first solve in units
of the chained solve of the same process.

``--calls`` counts instead the Python-level calls of one tick (functions, methods and builtins
that ``cProfile`` sees: not numpy's ufuncs or Cython functions such as MuJoCo's), per
implementation, over the sweep and the approach: the per-call overhead is what a tick of this
size costs, so the count is the figure the cost follows.

``--old PATH`` also times another implementation (a file or a package directory defining
``IKConfig`` and ``MultiArmIK`` with the same interface, e.g. a copy of an earlier
``coreach/robots/ik.py`` or ``coreach/robots/ik/`` kept outside the repository), alternated
round by round with the current one; ``--old`` may be given twice (``old``, ``old2``). Only the
IK package is swapped: both use the installed ``coreach.kernels``, so a change of a kernel is
compared by running this benchmark on each tree instead (``PYTHONPATH=<tree>/src``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time
from collections.abc import Iterable
from types import ModuleType

import numpy as np

# One core: no BLAS threads competing with the loop.
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import mujoco  # noqa: E402

from coreach.robots.cell import Cell  # noqa: E402
from coreach.robots.cell_config import CellConfig  # noqa: E402
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)

DT = 0.002  # [s], the 500 Hz control tick
OPTIONS = {"orientation_cost": 1.0, "speed_scale": 0.8}  # the scenarios' IKConfig overrides


def _load(path: str, name: str = "coreach_ik_under_test") -> ModuleType:
    if os.path.isdir(path):
        # A package: its relative imports resolve under the name it is loaded as.
        spec = importlib.util.spec_from_file_location(
            name, os.path.join(path, "__init__.py"), submodule_search_locations=[path]
        )
    else:
        spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"--old: cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    # dataclasses look their module up by name while the class is built.
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _targets(
    module: ModuleType, cfg: CellConfig, ticks: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Half a joint-space sweep around home, half an approach to one shared point."""
    ik = module.MultiArmIK(cfg, module.IKConfig(**OPTIONS))
    rng = np.random.default_rng(0)
    amp = rng.uniform(0.2, 0.4, size=cfg.q_home.shape)
    phase = rng.uniform(0.0, 2.0 * np.pi, size=cfg.q_home.shape)
    out = []
    half = ticks // 2
    for k in range(half):
        q = cfg.q_home + amp * np.sin(2.0 * np.pi * 0.5 * k * DT + phase)
        q = np.clip(q, ik.lower + 0.05, ik.upper - 0.05)
        out.append(ik.fk(q))
    p0, quat = out[-1]
    meet = np.array([0.55, 0.0, 0.45])
    for k in range(ticks - half):
        a = min(1.0, k / (0.6 * (ticks - half)))
        out.append(((1.0 - a) * p0 + a * meet, quat))
    return out


def _time_ik(module: ModuleType, cfg: CellConfig, targets) -> tuple[float, float]:
    """Mean wall time and thread CPU time of one chained solve over the sequence [s] (on a
    shared machine the CPU time is the steadier figure)."""
    ik = module.MultiArmIK(cfg, module.IKConfig(**OPTIONS))
    p, quat = targets[0]
    ik.solve(cfg.q_home, p, quat, DT)
    t0, c0 = time.perf_counter(), time.thread_time()
    for p, quat in targets[1:]:
        ik.solve_chained(p, quat, DT)
    n = len(targets) - 1
    return (time.perf_counter() - t0) / n, (time.thread_time() - c0) / n


def _per_tick(modules: dict[str, ModuleType], cfg: CellConfig, targets, rounds: int) -> dict:
    """Thread CPU time [us] per tick of each implementation, alternated tick by tick (the order
    turned every round), as means over all ticks, the sweep and the approach."""
    cpu: dict[str, list[int]] = {name: [] for name in modules}
    peers: dict[str, list[int]] = {"mj_step": [], "fk": []}
    sim = Cell.build(cfg)
    sim_data = mujoco.MjData(sim.model)
    sim.reset(sim_data)
    fk_model = Cell.build(cfg, kinematic_only=True).model
    fk_data = mujoco.MjData(fk_model)
    same = True
    for r in range(rounds):
        iks = {n: m.MultiArmIK(cfg, m.IKConfig(**OPTIONS)) for n, m in modules.items()}
        for ik in iks.values():
            ik.solve(cfg.q_home, *targets[0], DT)
        order = list(iks) if r % 2 == 0 else list(iks)[::-1]
        for p, quat in targets[1:]:
            for name in order:
                t0 = time.thread_time_ns()
                iks[name].solve_chained(p, quat, DT)
                cpu[name].append(time.thread_time_ns() - t0)
            t0 = time.thread_time_ns()
            mujoco.mj_step(sim.model, sim_data)
            t1 = time.thread_time_ns()
            mujoco.mj_kinematics(fk_model, fk_data)
            mujoco.mj_comPos(fk_model, fk_data)
            t2 = time.thread_time_ns()
            peers["mj_step"].append(t1 - t0)
            peers["fk"].append(t2 - t1)
        finals = [ik.solve_chained(*targets[-1], DT).q_next for ik in iks.values()]
        same = same and all(np.array_equal(finals[0], f) for f in finals[1:])
    n = len(targets) - 1
    sweep = np.tile(np.arange(n) < len(targets) // 2 - 1, rounds)
    step = float(np.mean(peers["mj_step"])) / 1e3
    fk = float(np.mean(peers["fk"])) / 1e3
    out: dict = {"same_commands": same, "peer_mj_step_cpu_us": step, "peer_fk_cpu_us": fk}
    for name, ts in cpu.items():
        t = np.array(ts) / 1e3
        out[name] = {
            "cpu_us_per_tick": float(t.mean()),
            "cpu_us_per_tick_sweep": float(t[sweep].mean()),
            "cpu_us_per_tick_approach": float(t[~sweep].mean()),
            "cpu_us_per_tick_p50": float(np.median(t)),
            "ik_tick_over_mj_step": float(t.mean()) / step,
            "ik_tick_over_fk": float(t.mean()) / fk,
        }
    return out


def _first(modules: dict[str, ModuleType], cfg: CellConfig, targets, rounds: int) -> dict:
    """Thread CPU time [us] of a new IK's first solve, of that solve repeated at once, and of
    the chained solves after it (medians over the rounds), per implementation."""
    first: dict[str, list[int]] = {name: [] for name in modules}
    again: dict[str, list[int]] = {name: [] for name in modules}
    chained: dict[str, list[int]] = {name: [] for name in modules}
    rng = np.random.default_rng(1)
    for r in range(rounds):
        q = cfg.q_home + rng.uniform(-0.02, 0.02, size=cfg.q_home.shape)
        order = list(modules) if r % 2 == 0 else list(modules)[::-1]
        for name in order:
            module = modules[name]
            ik = module.MultiArmIK(cfg, module.IKConfig(**OPTIONS))
            prepare = getattr(ik, "prepare", None)
            if prepare is not None:
                prepare(DT)
            for times in (first[name], again[name]):
                t0 = time.thread_time_ns()
                ik.solve(q, *targets[0], DT)
                times.append(time.thread_time_ns() - t0)
            for p, quat in targets[1:21]:
                t0 = time.thread_time_ns()
                ik.solve_chained(p, quat, DT)
                chained[name].append(time.thread_time_ns() - t0)
    out: dict = {}
    for name in modules:
        f, a, c = (float(np.median(x)) / 1e3 for x in (first[name], again[name], chained[name]))
        out[name] = {
            "first_cpu_us": f,
            "first_repeated_cpu_us": a,
            "chained_cpu_us": c,
            "first_over_chained": f / c,
        }
    return out


def _calls(modules: dict[str, ModuleType], cfg: CellConfig, targets) -> dict:
    """Python-level calls per chained tick (cProfile's count), over the sweep and the approach."""
    import cProfile
    import pstats

    out: dict = {}
    half = len(targets) // 2
    for name, module in modules.items():
        ik = module.MultiArmIK(cfg, module.IKConfig(**OPTIONS))
        ik.solve(cfg.q_home, *targets[0], DT)
        counts = {}
        for part, chunk in (("sweep", targets[1:half]), ("approach", targets[half:])):
            profile = cProfile.Profile()
            profile.enable()
            for p, quat in chunk:
                ik.solve_chained(p, quat, DT)
            profile.disable()
            stats = pstats.Stats(profile)
            calls = sum(entry[1] for entry in stats.stats.values())  # type: ignore[attr-defined]
            # The profiler's own disable() is one call of the count.
            counts[f"calls_per_tick_{part}"] = (calls - 1) / len(chunk)
        out[name] = counts
    return out


def _physics_peer(cfg: CellConfig, n: int = 3000) -> float:
    cell = Cell.build(cfg)
    data = mujoco.MjData(cell.model)
    cell.reset(data)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(cell.model, data)
    return (time.perf_counter() - t0) / n


def _add_ratios(result: dict, names: Iterable[str], metrics: dict[str, str]) -> None:
    """Add ``current_over_<name><suffix>``: the current implementation's figure
    ``result["current"][key]`` over each other implementation's, for every ``suffix: key``."""
    for name in names:
        if name != "current":
            for suffix, key in metrics.items():
                result[f"current_over_{name}{suffix}"] = result["current"][key] / result[name][key]


def _print_ratios(result: dict) -> None:
    """The current implementation's ratios to the others (keys ``current_over_*``)."""
    for key in result:
        if key.startswith("current_over_"):
            print(f"  {key}: {result[key]:.3f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--ticks", type=int, default=2000, help="ticks per round (default 2000)")
    parser.add_argument("--rounds", type=int, default=3, help="alternated rounds (default 3)")
    parser.add_argument(
        "--old", action="append", default=[], help="file or package of another ik to compare"
    )
    parser.add_argument(
        "--per-tick", action="store_true", help="alternate the implementations tick by tick"
    )
    parser.add_argument(
        "--first", action="store_true", help="time a new IK's first solve (see the module)"
    )
    parser.add_argument(
        "--calls", action="store_true", help="count the Python-level calls of a tick"
    )
    args = parser.parse_args()
    import coreach.robots.ik as current

    cfg = CellConfig.default()
    modules = {"current": current}
    for k, path in enumerate(args.old):
        label = "old" if k == 0 else f"old{k + 1}"
        modules[label] = _load(path, f"coreach_ik_under_test_{k}")
    targets = _targets(current, cfg, args.ticks)
    if args.calls:
        result = _calls(modules, cfg, targets)
        result.update(cpu=cpu_model(), ticks=args.ticks)
        _add_ratios(result, modules, {f"_{part}_calls": f"calls_per_tick_{part}" for part in ("sweep", "approach")})
        if args.json:
            print(json.dumps(result, indent=2))
        else:
            print(f"CPU: {result['cpu']}")
            for name in modules:
                r = result[name]
                print(f"  {name:8s} Python calls per tick: sweep {r['calls_per_tick_sweep']:.1f}, "
                      f"approach {r['calls_per_tick_approach']:.1f}")
            _print_ratios(result)
        return 0
    if args.first:
        result = _first(modules, cfg, targets, max(args.rounds, 20))
        result.update(cpu=cpu_model(), load_average=list(os.getloadavg()))
        _add_ratios(result, modules, {"_first_cpu": "first_cpu_us"})
        if args.json:
            print(json.dumps(result, indent=2))
        else:
            print(f"CPU: {result['cpu']}; load average {result['load_average'][0]:.2f}")
            for name in modules:
                r = result[name]
                print(f"  {name:8s} first solve {r['first_cpu_us']:6.1f} us CPU (repeated at once "
                      f"{r['first_repeated_cpu_us']:.1f}), chained {r['chained_cpu_us']:.1f}: "
                      f"first / chained {r['first_over_chained']:.2f}")
            _print_ratios(result)
        return 0
    if args.per_tick:
        result = _per_tick(modules, cfg, targets, args.rounds)
        result.update(cpu=cpu_model(), load_average=list(os.getloadavg()), ticks=args.ticks)
        _add_ratios(result, modules, {f"{part}_cpu": f"cpu_us_per_tick{part}" for part in ("", "_sweep", "_approach")})
        if args.json:
            print(json.dumps(result, indent=2))
        else:
            print(f"CPU: {result['cpu']}; load average {result['load_average'][0]:.2f}; "
                  f"same commands: {result['same_commands']}; peers (CPU): mj_step "
                  f"{result['peer_mj_step_cpu_us']:.1f} us, mj_kinematics + mj_comPos "
                  f"{result['peer_fk_cpu_us']:.2f} us")
            for name in modules:
                r = result[name]
                print(f"  {name:8s} CPU {r['cpu_us_per_tick']:6.1f} us/tick (sweep "
                      f"{r['cpu_us_per_tick_sweep']:.1f}, approach {r['cpu_us_per_tick_approach']:.1f})"
                      f" = {r['ik_tick_over_mj_step']:.2f} mj_steps = {r['ik_tick_over_fk']:.1f} FKs")
            _print_ratios(result)
        return 0
    times: dict[str, list[float]] = {name: [] for name in modules}
    cpu: dict[str, list[float]] = {name: [] for name in modules}
    steps = []
    for _ in range(args.rounds):
        # Alternated, so that a drift of the machine's speed hits all alike.
        steps.append(_physics_peer(cfg))
        for name, module in modules.items():
            wall, thread = _time_ik(module, cfg, targets)
            times[name].append(wall)
            cpu[name].append(thread)
    step = float(np.median(steps))
    result: dict = {
        "cpu": cpu_model(),
        # The machine's 1, 5 and 15 minute load at the end: on a shared machine only ratios count.
        "load_average": list(os.getloadavg()),
        "ticks": args.ticks,
        "rounds": args.rounds,
        "mj_step_us": 1e6 * step,
    }
    for name, ts in times.items():
        t = float(np.median(ts))
        result[name] = {
            "us_per_solve": 1e6 * t,
            "us_per_solve_rounds": [1e6 * x for x in ts],
            "cpu_us_per_solve": 1e6 * float(np.median(cpu[name])),
            "cpu_us_per_solve_rounds": [1e6 * x for x in cpu[name]],
            "ik_tick_over_physics_step": t / step,
        }
    _add_ratios(result, modules, {"": "us_per_solve", "_cpu": "cpu_us_per_solve"})
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"CPU: {result['cpu']}; load average {result['load_average'][0]:.2f}; mj_step {result['mj_step_us']:.1f} us")
        for name in times:
            r = result[name]
            steps = r["ik_tick_over_physics_step"]
            print(
                f"  {name:8s} {r['us_per_solve']:7.1f} us/solve = {steps:.1f} mj_steps "
                f"(CPU {r['cpu_us_per_solve']:.1f} us)"
            )
        for name in modules:
            if name != "current":
                print(
                    f"  current / {name}: {result[f'current_over_{name}']:.2f} "
                    f"(CPU {result[f'current_over_{name}_cpu']:.2f})"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
