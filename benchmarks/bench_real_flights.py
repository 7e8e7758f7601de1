"""Real ball flights (Qualisys motion capture): prediction error of the default tracker.

Data: the seven flights in ``../shared/data/real_ball/`` (a copy with its attribution is in
``tests/data/real_ball/``; README there). Each file holds the wind-up (the ball carried and held
in the hand), the flight and the first floor contact; ``flights.json`` gives each flight's start
(found by an acceleration test, may still hold 1-5 samples of the hand's last push) and end.

Per flight and per observed span ``T`` in ``OBSERVED_S``:

- ours: the default tracker, ``ObjectTracker(TrackerConfig())``, fed every sample from 0.1 s
  before the flight start up to ``T`` after it, on its own (no release time, no model, no drag
  told). It predicts the position at ``flight end - 0.15 s``, compared with the measured sample
  nearest to that time;
- peers, in the same run, on the flight-only samples ``[start, start + T]`` (told the release):
  least squares with gravity known (``peer_ls_g``), and with gravity and drag known
  (``peer_ls_g_drag``, k = 0.009 /m from the README, (B1) integrated by scipy's ``solve_ivp``,
  fitted by ``scipy.optimize.least_squares``);
- ``release_error_ms``: the tracker's release estimate (``ObjectTracker.flight_start``) minus
  the file's flight start [ms];
- ``listed_start_evidence``: whether the file's start is itself where the push ends: ``|a -
  g|`` [m/s^2] of a free quadratic over the 40 ms before and the 40 ms after the listed start,
  and the same around the tracker's release (a release has the hand's push, 20-60 m/s^2,
  before it and free flight, a few m/s^2 of noise, after it);
- ``release_error_sim_ms``: the same tracker on simulated throws from the hand
  (``synthetic.simulate_hand_throw``: carried, held, a push, a linear let-go of 10-40 ms, a
  ball's drag) at 100, 200 and 300 Hz with 1 and 3 mm noise, release estimate minus the true
  release (the let-go's end) [ms].

Targets (issue 9): at 0.2 s observed, median <= 3 cm and p90 <= 5 cm; at 0.3 s, median <= 2 cm
and p90 <= 3 cm; both at least as good as ``peer_ls_g_drag``; release within 30 ms.

    python benchmarks/bench_real_flights.py [--json] [--data DIR]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

from coreach.predict.tracker import ObjectTracker, TrackerConfig  # noqa: E402
from machine import cpu_model  # noqa: E402 (benchmarks/machine.py)

OBSERVED_S = (0.1, 0.2, 0.3)
LEAD_IN_S = 0.1
TARGET_BEFORE_END_S = 0.15
K_BALL = 0.009
G = np.array([0.0, 0.0, -9.81])
Q_ID = np.array([1.0, 0.0, 0.0, 0.0])
_HERE = Path(__file__).resolve().parent
DEFAULT_DATA = _HERE.parent.parent / "shared" / "data" / "real_ball"
if not DEFAULT_DATA.exists():
    DEFAULT_DATA = _HERE.parent / "tests" / "data" / "real_ball"


def load_flights(data: Path) -> list[dict]:
    """The flights of ``flights.json``, each with its samples ``t`` (n,) and ``p`` (n, 3)."""
    meta = json.loads((data / "flights.json").read_text())
    out = []
    for m in meta:
        arr = np.loadtxt(data / m["file"], delimiter=",", skiprows=1)
        out.append(dict(m, t=arr[:, 0], p=arr[:, 1:4]))
    return out


def target_sample(flight: dict) -> tuple[float, np.ndarray]:
    """The measured sample nearest to ``flight end - 0.15 s``."""
    t_target = flight["flight_end_s"] - TARGET_BEFORE_END_S
    i = int(np.argmin(np.abs(flight["t"] - t_target)))
    return float(flight["t"][i]), flight["p"][i]


def run_tracker(flight: dict, observed_s: float, config: TrackerConfig | None = None) -> tuple[ObjectTracker, float]:
    """Feed the tracker from 0.1 s before the flight start to ``observed_s`` after it."""
    tracker = ObjectTracker(config if config is not None else TrackerConfig())
    t, p = flight["t"], flight["p"]
    start = flight["flight_start_s"]
    for k in np.flatnonzero((t >= start - LEAD_IN_S) & (t <= start + observed_s + 1e-9)):
        tracker.update(float(t[k]), p[k], Q_ID)
    return tracker, start


def peer_ls_gravity(t: np.ndarray, p: np.ndarray, t_eval: float) -> np.ndarray:
    """Least squares on p = p0 + v0 tau + g tau^2 / 2 (gravity known)."""
    tau = t - t[0]
    design = np.stack((np.ones_like(tau), tau), axis=1)
    sol, *_ = np.linalg.lstsq(design, p - 0.5 * np.outer(tau**2, G), rcond=None)
    te = t_eval - t[0]
    return sol[0] + sol[1] * te + 0.5 * G * te**2


def _drag_flight(x0: np.ndarray, taus: np.ndarray, k: float) -> np.ndarray:
    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        v = y[3:]
        return np.r_[v, G - k * np.linalg.norm(v) * v]

    sol = solve_ivp(rhs, (0.0, float(taus[-1])), x0, t_eval=taus, rtol=1e-8, atol=1e-10)
    return sol.y[:3].T


def peer_ls_gravity_drag(t: np.ndarray, p: np.ndarray, t_eval: float, k: float = K_BALL) -> np.ndarray:
    """Least squares on (B1) with gravity and drag ``k`` known: fits p0, v0."""
    tau = t - t[0]
    v_init = (p[-1] - p[0]) / max(tau[-1], 1e-3) - 0.5 * G * tau[-1]

    def resid(x: np.ndarray) -> np.ndarray:
        return (_drag_flight(x, tau, k) - p).ravel()

    sol = least_squares(resid, np.r_[p[0], v_init])
    return _drag_flight(sol.x, np.array([0.0, t_eval - t[0]]), k)[-1]


def flight_onset(flight: dict, k: float = K_BALL) -> float:
    """Where free flight begins by the data itself [s]: the earliest sample from which the
    samples continue a robust drag fit of the clean flight (``[start + 0.06, start + 0.35]`` s)
    extrapolated backwards, within 3 robust residual scales (two misses in a row end it).

    An independent reference for the release time: ``flights.json``'s start comes from an
    acceleration test and may hold some of the hand's push (or miss the flight's first samples).
    """
    t, p = flight["t"], flight["p"]
    start = flight["flight_start_s"]
    m = (t >= start + 0.06) & (t <= start + 0.35)
    tt, pp = t[m], p[m]

    def resid(x: np.ndarray) -> np.ndarray:
        return (_drag_flight(x, tt - tt[0], k) - pp).ravel()

    v_init = (pp[-1] - pp[0]) / (tt[-1] - tt[0]) - 0.5 * G * (tt[-1] - tt[0])
    sol = least_squares(resid, np.r_[pp[0], v_init], loss="soft_l1", f_scale=0.004)
    r = np.linalg.norm(resid(sol.x).reshape(-1, 3), axis=1)
    scale = float(np.median(r)) / 1.54
    earlier = np.flatnonzero((t < tt[0]) & (t >= start - 0.2))[::-1]
    if earlier.shape[0] == 0:
        return float(tt[0])

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        v = y[3:]
        return np.r_[v, G - k * np.linalg.norm(v) * v]

    back = solve_ivp(rhs, (0.0, float(t[earlier[-1]] - tt[0])), sol.x, t_eval=t[earlier] - tt[0], rtol=1e-8, atol=1e-10)
    err = np.linalg.norm(back.y[:3].T - p[earlier], axis=1)
    onset, misses = float(tt[0]), 0
    for i, e in zip(earlier, err, strict=True):
        if e > 3.0 * scale:
            misses += 1
            if misses == 2:
                break
        else:
            misses = 0
            onset = float(t[i])
    return onset


def local_push(flight: dict, t_from: float, width_s: float) -> float:
    """``|a - g|`` [m/s^2] of a free quadratic fitted over ``[t_from, t_from + width_s]`` (a
    negative width: the span before ``t_from``)."""
    t, p = flight["t"], flight["p"]
    lo, hi = sorted((t_from, t_from + width_s))
    m = (t >= lo - 1e-9) & (t <= hi + 1e-9)
    if np.count_nonzero(m) < 4:
        return float("nan")
    tau = t[m] - t_from
    design = np.stack((np.ones_like(tau), tau, 0.5 * tau**2), axis=1)
    coef, *_ = np.linalg.lstsq(design, p[m], rcond=None)
    return float(np.linalg.norm(coef[2] - G))


PUSH_SPAN_S = 0.04
"""Span of the one-sided push test before and after a candidate release [s]."""

SIM_RATES_HZ = (100.0, 200.0, 300.0)
SIM_NOISE_M = (0.001, 0.003)
SIM_LETGO_S = (0.01, 0.02, 0.04)
SIM_SEEDS = 4


def simulated_release_errors() -> np.ndarray:
    """Release estimate minus the true release [ms] on simulated hand throws (NaN: none found)."""
    from coreach.predict.synthetic import observe, simulate_hand_throw

    out = []
    for rate in SIM_RATES_HZ:
        for noise in SIM_NOISE_M:
            for letgo in SIM_LETGO_S:
                for seed in range(SIM_SEEDS):
                    rng = np.random.default_rng(seed)
                    motion, t_release, _ = simulate_hand_throw(rng, rate_hz=rate, letgo_s=letgo, drag_coefficient=K_BALL)
                    p, q = observe(motion, rng, noise)
                    tracker = ObjectTracker(TrackerConfig())
                    for k in np.flatnonzero(motion.times <= t_release + 0.3):
                        tracker.update(float(motion.times[k]), p[k], q[k])
                    fs = tracker.flight_start
                    out.append(float("nan") if fs is None else (fs - t_release) * 1e3)
    return np.array(out)


def evaluate(flights: list[dict], config: TrackerConfig | None = None) -> dict:
    """Errors of ours and the peers per observed span; release errors."""
    ours, ls_g, ls_gd, release = [], [], [], []
    for obs in OBSERVED_S:
        row, row_g, row_gd, row_r = [], [], [], []
        for f in flights:
            t_target, p_target = target_sample(f)
            tracker, start = run_tracker(f, obs, config)
            row.append(float(np.linalg.norm(tracker.predict([t_target]).positions[0] - p_target)))
            fs = tracker.flight_start
            row_r.append(float("nan") if fs is None else (fs - start) * 1e3)
            m = (f["t"] >= start) & (f["t"] <= start + obs + 1e-9)
            row_g.append(float(np.linalg.norm(peer_ls_gravity(f["t"][m], f["p"][m], t_target) - p_target)))
            row_gd.append(float(np.linalg.norm(peer_ls_gravity_drag(f["t"][m], f["p"][m], t_target) - p_target)))
        ours.append(row)
        ls_g.append(row_g)
        ls_gd.append(row_gd)
        release.append(row_r)
    onsets = np.array([flight_onset(f) for f in flights])
    ours_t = [f["flight_start_s"] + r * 1e-3 for f, r in zip(flights, release[-1], strict=True)]
    push_listed = np.array([[local_push(f, f["flight_start_s"], w) for w in (-PUSH_SPAN_S, PUSH_SPAN_S)] for f in flights])
    push_ours = np.array([[local_push(f, t0, w) for w in (-PUSH_SPAN_S, PUSH_SPAN_S)] for f, t0 in zip(flights, ours_t, strict=True)])
    return {
        "ours": np.array(ours), "ls_g": np.array(ls_g), "ls_gd": np.array(ls_gd), "release": np.array(release),
        "onset": onsets, "push_listed": push_listed, "push_ours": push_ours,
    }


def _stats(err: np.ndarray) -> tuple[list[float], list[float]]:
    cm = err * 100.0
    return [round(float(np.median(r)), 2) for r in cm], [round(float(np.percentile(r, 90)), 2) for r in cm]


def _sim_summary(err: np.ndarray) -> dict:
    found = err[np.isfinite(err)]
    return {
        "throws": int(err.shape[0]),
        "rates_hz": list(SIM_RATES_HZ), "noise_m": list(SIM_NOISE_M), "letgo_s": list(SIM_LETGO_S),
        "found": int(found.shape[0]),
        "within_30_ms": int(np.count_nonzero(np.abs(found) <= 30.0)),
        "min": round(float(found.min()), 1) if found.size else None,
        "median": round(float(np.median(found)), 1) if found.size else None,
        "max": round(float(found.max()), 1) if found.size else None,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder with flights.json and the CSV files")
    args = parser.parse_args(argv)
    logging.getLogger("coreach").setLevel(logging.ERROR)
    t0 = time.perf_counter()
    flights = load_flights(args.data)
    res = evaluate(flights)
    sim = simulated_release_errors()
    med, p90 = _stats(res["ours"])
    g_med, g_p90 = _stats(res["ls_g"])
    gd_med, gd_p90 = _stats(res["ls_gd"])
    rel = res["release"]
    out = {
        "flights": [f["file"] for f in flights],
        "observed_s": list(OBSERVED_S),
        "median_error_cm": med,
        "p90_error_cm": p90,
        "peer_ls_g": {"median_error_cm": g_med, "p90_error_cm": g_p90},
        "peer_ls_g_drag": {"median_error_cm": gd_med, "p90_error_cm": gd_p90, "drag_coefficient_per_m": K_BALL},
        "ratio_median_to_peer_ls_g_drag": [round(a / b, 3) for a, b in zip(med, gd_med, strict=True)],
        "ratio_p90_to_peer_ls_g_drag": [round(a / b, 3) for a, b in zip(p90, gd_p90, strict=True)],
        "release_error_ms": {
            "reference": "flights.json flight_start_s",
            "per_flight": [[None if not np.isfinite(x) else round(float(x), 1) for x in row] for row in rel],
            "max_abs": [None if not np.isfinite(row).all() else round(float(np.max(np.abs(row))), 1) for row in rel],
        },
        "release_error_vs_onset_ms": {
            "reference": "flight_onset(): earliest sample continuing a robust drag fit of the clean flight backwards",
            "onset_minus_flights_json_ms": [round(float(o - f["flight_start_s"]) * 1e3, 1) for o, f in zip(res["onset"], flights, strict=True)],
            "per_flight": [
                [None if not np.isfinite(x) else round(float(x - (o - f["flight_start_s"]) * 1e3), 1) for x, o, f in zip(row, res["onset"], flights, strict=True)]
                for row in rel
            ],
        },
        "listed_start_evidence": {
            "what": (
                "|a - g| [m/s^2] of a free quadratic over the 40 ms [before, after] the time: a release has the push"
                " (20-60) before it and free flight (noise, a few m/s^2) after it"
            ),
            "at_flights_json_start": [[round(float(x), 1) for x in row] for row in res["push_listed"]],
            "at_tracker_release": [[round(float(x), 1) for x in row] for row in res["push_ours"]],
        },
        "release_error_sim_ms": _sim_summary(sim),
        "per_flight_error_cm": [[round(float(x) * 100, 2) for x in row] for row in res["ours"]],
        "cpu": cpu_model(),
        "wall_time_s": round(time.perf_counter() - t0, 1),
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"CPU: {out['cpu']}")
    print(f"{len(flights)} real flights, tracker TrackerConfig() fed from {LEAD_IN_S} s before the release")
    print(f"{'observed':>9} {'ours med':>9} {'ours p90':>9} {'LS g med':>9} {'LS g p90':>9} {'LS g+k med':>11} {'LS g+k p90':>11} {'ratio med':>9} {'release max |ms|':>17}")
    for i, obs in enumerate(OBSERVED_S):
        print(
            f"{obs:>8.1f}s {med[i]:>9.2f} {p90[i]:>9.2f} {g_med[i]:>9.2f} {g_p90[i]:>9.2f} {gd_med[i]:>11.2f} {gd_p90[i]:>11.2f}"
            f" {out['ratio_median_to_peer_ls_g_drag'][i]:>9.2f} {out['release_error_ms']['max_abs'][i]!s:>17}"
        )
    print("release error per flight [ms] vs flights.json:", out["release_error_ms"]["per_flight"][-1])
    print("release error per flight [ms] vs the data's own onset:", out["release_error_vs_onset_ms"]["per_flight"][-1])
    print("onset - flights.json start [ms]:", out["release_error_vs_onset_ms"]["onset_minus_flights_json_ms"])
    ev = out["listed_start_evidence"]
    print("hand's |a - g| [m/s^2] at flights.json start:", ev["at_flights_json_start"], "at our release:", ev["at_tracker_release"])
    print("simulated throws from the hand, release error [ms]:", out["release_error_sim_ms"])
    print(f"wall time {out['wall_time_s']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
