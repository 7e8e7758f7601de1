"""The three experiments in closed loop (MuJoCo, mink IK, tracker, intercept search, planner).

Each runs once with the default seed, as short as the experiment allows; together about 10 s.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from coreach.cli import main
from coreach.sim.config import ScenarioConfig
from coreach.sim.log import log_columns, read_log
from coreach.sim.person import PersonConfig
from coreach.sim.scenarios import run_scenario

SUMMARY_KEYS = {
    "scenario", "seed", "success", "t_intercept", "arms", "arrival_spread_s", "min_arm_distance_m",
    "max_joint_speed_ratio", "joint_limit_violations", "rejected_samples",
    "reaching_points_in_object", "wall_time_s", "realtime_factor",
}


@pytest.fixture(scope="module")
def throw_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("throw")
    return run_scenario("throw", seed=0, out_dir=out), out


def test_throw_every_hand_within_2cm_at_one_instant(throw_run):
    s, _ = throw_run
    assert s["success"]
    for arm in s["arms"]:
        assert arm["position_error_m"] <= 0.02
        # The rod passes at 3-4 m/s; the hands move with it but cannot match it.
        assert 1.0 < arm["relative_speed_mps"] < 5.0
    assert 0.4 < s["t_intercept"] < 0.7
    assert s["arrival_spread_s"] is not None and s["arrival_spread_s"] <= 0.02
    # Measured joint motion (not only the IK's commands) within the datasheet limits.
    assert s["joint_limit_violations"] == 0 and s["max_joint_speed_ratio"] <= 1.0
    assert s["arm_arm_contacts"] == 0 and s["min_arm_distance_m"] > 0.04
    assert not s["physics_unstable"]


def test_throw_searches_the_intercept_at_the_configured_frame_rate(throw_run):
    """Default: every second frame once an intercept exists; with replan_every = 1, every frame."""
    from coreach.sim.config import ControlConfig

    s, _ = throw_run
    split = s["estimation_split_s"]
    assert 0.45 * split["mocap_frames"] <= split["replans"] <= 0.55 * split["mocap_frames"] + 2
    every = run_scenario("throw", seed=0, config=ScenarioConfig(control=ControlConfig(replan_every=1)))
    assert every["estimation_split_s"]["replans"] == every["estimation_split_s"]["mocap_frames"]
    assert every["success"]


_TIMING_KEYS = ("wall_time_s", "realtime_factor", "time_split_s", "estimation_split_s", "loop")


def test_an_event_hook_sees_every_tick_with_the_run_and_changes_nothing_by_itself(throw_run):
    from coreach.sim.scenarios import run_experiment

    seen = []

    def watch(run, t):
        seen.append((t, run.planner_started_at))
        return False

    result = run_experiment("throw", seed=0, events=watch)
    plain, _ = throw_run
    strip = lambda s: {k: v for k, v in s.items() if k not in _TIMING_KEYS}  # noqa: E731
    assert strip(result.summary) == strip(plain)
    t = result.log.column("t")
    assert [x[0] for x in seen] == pytest.approx(list(t))
    assert seen[0][1] is None and seen[-1][1] is not None


def test_an_event_hook_ends_the_run_and_pushes_an_arm():
    from coreach.sim.scenarios import run_experiment

    def stop(push):
        def events(run, t):
            if push:
                run.world.set_push(0, np.array([0.0, 0.0, 40.0]))
            return t >= 0.1

        return events

    pushed = run_experiment("throw", seed=0, events=stop(True))
    free = run_experiment("throw", seed=0, events=stop(False))
    assert pushed.log.column("t")[-1] == pytest.approx(0.1, abs=0.003)
    assert not pushed.summary["success"]
    # Pushed up, the first hand ends higher than without the push; the other one barely moves.
    dz = pushed.log.arm_block("ee_p")[-1, :, 2] - free.log.arm_block("ee_p")[-1, :, 2]
    assert dz[0] > 0.005 and abs(dz[1]) < dz[0]


def test_throw_writes_summary_log_and_figures(throw_run):
    s, out = throw_run
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert [a["model"] for a in summary["arms"]] == ["lbr_iiwa_14_r820", "lwr_4_plus"]
    assert {"model", "position_error_m", "orientation_error_deg", "relative_speed_mps"} <= set(summary["arms"][0])
    assert np.array(summary["reaching_points_in_object"]).shape == (2, 7)
    log = read_log(out / "log.csv")
    assert list(log) == log_columns(2)
    t = log["t"]
    assert np.allclose(np.diff(t), 0.002)
    assert all(np.isfinite(log[c]).all() for c in log if not (c == "gamma" or c.startswith(("vo_", "arm0_virtual", "arm1_virtual"))))
    for name in ("paths_3d.png", "distances.png", "gamma.png", "joint_speeds.png"):
        assert (out / name).stat().st_size > 10_000


def test_handover_hands_close_and_hold_the_box_after_the_person_lets_go():
    # A person starting 1.1-1.3 m away: the same walk, a shorter run.
    cfg = ScenarioConfig(person=PersonConfig(start_x=(1.1, 1.3)))
    s = run_scenario("handover", seed=0, config=cfg)
    assert s["success"]
    assert s["t_hands_closed"] is not None and s["t_released"] > s["t_hands_closed"]
    assert all(a["position_error_m"] <= 0.02 for a in s["arms"])
    assert abs(s["box_drop_m"]) < 0.01
    assert s["joint_limit_violations"] == 0 and s["arm_arm_contacts"] == 0


def test_perturb_the_other_arm_follows_and_both_reconverge():
    s = run_scenario("perturb", seed=0)
    assert s["success"] and s["converged_before_push"]
    pushed = s["pushed_arm"]
    # The pair moves as one: the formation changes by far less than the pushed arm moves.
    assert s["push_displacement_m"][pushed] > 0.03
    assert s["sync_error_m"] < 0.3 * s["push_displacement_m"][pushed]
    assert s["push_displacement_m"][1 - pushed] > 0.5 * s["push_displacement_m"][pushed]
    assert s["recovery_time_s"] is not None and s["recovery_time_s"] <= 0.5


def test_cli_refuses_a_bad_config_naming_the_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[control]\nrate_hz = 'fast'\n")
    assert main(["run", "throw", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "control.rate_hz" in err


def test_cli_refuses_a_bad_trajectory_naming_line_and_column(tmp_path, capsys):
    bad = tmp_path / "traj.csv"
    bad.write_text("t,px,py,pz,qw,qx,qy,qz\n0,2.5,0,0.4,1,0,0,0\n0.01,2.46,zero,0.42,1,0,0,0\n")
    assert main(["run", "throw", "--object-trajectory", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "line 3" in err and "'py'" in err


def test_a_recorded_throw_replays_through_motion_capture(tmp_path):
    # A ballistic path sampled irregularly (5-15 ms), as a user's recording would be.
    from coreach.so3 import quat_integrate
    from coreach.sim.scenarios import throw_envelope as throw_motion

    m = throw_motion(3)
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.005, 0.015, 80))
    t = np.concatenate([[0.0], t[t < 0.8]])
    g = np.array([0.0, 0.0, -9.81])
    rows = ["t,px,py,pz,qw,qx,qy,qz"]
    for ti in t:
        p = m["p0"] + m["v0"] * ti + 0.5 * g * ti * ti
        rows.append(",".join(f"{v:.6f}" for v in [ti, *p, *quat_integrate(m["q0"], m["w0"], ti)]))
    path = tmp_path / "throw.csv"
    path.write_text("\n".join(rows) + "\n")
    s = run_scenario("throw", seed=3, object_trajectory=path)
    assert s["success"]
    assert all(a["position_error_m"] <= 0.02 for a in s["arms"])


def _rod_throw_with_drag_and_spin(seed: int) -> "ObjectTrajectory":
    """A thrown rod with quadratic drag and spin, sampled at 240 Hz: not what the sim makes."""
    from coreach.sim.scenarios import throw_envelope as throw_motion
    from coreach.sim.trajectory_file import ObjectTrajectory
    from coreach.so3 import quat_integrate

    m = throw_motion(seed)
    dt = 1.0 / 240.0
    p, v, q = m["p0"].copy(), m["v0"] * 1.03, m["q0"].copy()
    w = np.array([0.0, 1.5, m["w0"][2] + 0.5])
    times, ps, qs = [], [], []
    for k in range(int(0.8 / dt)):
        times.append(k * dt)
        ps.append(p.copy())
        qs.append(q.copy())
        for _ in range(10):  # fine integration between samples
            a = np.array([0.0, 0.0, -9.81]) - 0.05 * np.linalg.norm(v) * v
            v = v + a * dt / 10
            p = p + v * dt / 10
            q = quat_integrate(q, w, dt / 10)
    return ObjectTrajectory(np.array(times), np.array(ps), np.array(qs))


def _walk_towards_the_cell() -> "ObjectTrajectory":
    from coreach.sim.trajectory_file import ObjectTrajectory
    from coreach.so3 import quat_from_axis_angle

    t = np.arange(0.0, 6.0, 0.01)
    x = 1.25 - 0.55 * np.clip(t / 3.0, 0.0, 1.0) ** 2 * (3 - 2 * np.clip(t / 3.0, 0.0, 1.0))
    p = np.stack([x, 0.02 * np.sin(2.0 * t), 0.55 + 0.01 * np.sin(6.0 * t)], axis=1)
    q = np.array([quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.05 * np.sin(1.5 * ti)) for ti in t])
    return ObjectTrajectory(t, p, q)


def _fixture_drifting() -> "ObjectTrajectory":
    from coreach.sim.trajectory_file import ObjectTrajectory

    t = np.array([0.0, 1.0, 2.5])
    p = np.array([[0.66, 0.0, 0.6], [0.66, 0.0, 0.6], [0.68, 0.01, 0.61]])
    return ObjectTrajectory(t, p, np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))


@pytest.mark.parametrize(
    "scenario, make", [("throw", _rod_throw_with_drag_and_spin), ("handover", _walk_towards_the_cell), ("perturb", _fixture_drifting)]
)
def test_a_replayed_path_moves_the_object_exactly(tmp_path, scenario, make):
    """The simulated object (log obj_* columns) is the file's interpolated path at every tick."""
    from coreach.so3 import quat_angle

    traj = make(4) if scenario == "throw" else make()
    s = run_scenario(scenario, seed=4, object_trajectory=traj, out_dir=tmp_path)
    log = read_log(tmp_path / "log.csv")
    t = log["t"]
    p_log = np.stack([log[f"obj_p{a}"] for a in "xyz"], axis=1)
    q_log = np.stack([log[f"obj_q{a}"] for a in "wxyz"], axis=1)
    until = s.get("t_hands_closed") or np.inf  # once the hands close, the box follows them
    rows = np.flatnonzero(t < until)
    assert rows.size > 100
    for i in rows:
        p_file, q_file = traj.pose(float(t[i]))
        assert np.linalg.norm(p_log[i] - p_file) <= 1e-3, (i, t[i])
        assert float(quat_angle(q_log[i], q_file)) <= 1e-3
    if scenario == "handover":
        assert s["success"] and s["t_hands_closed"] is not None


def test_simulated_throws_exported_and_replayed_succeed_like_the_simulated_ones(tmp_path):
    """Round trip of seeds 0-49: ``export_trajectory`` writes the path that ``object_trajectory`` replays."""
    simulated = replayed = 0
    for seed in range(50):
        path = tmp_path / f"throw-{seed}.csv"
        simulated += run_scenario("throw", seed=seed, export_trajectory=path)["success"]
        replayed += run_scenario("throw", seed=seed, object_trajectory=path)["success"]
    assert simulated >= 45
    assert replayed >= 45


REAL_BALL = Path(__file__).parent / "data" / "real_ball"


@pytest.mark.parametrize("name", ["200hz_exp1.csv", "300hz_exp3.csv"])
def test_a_real_ball_flight_placed_in_the_cell_is_intercepted(name):
    """A Qualisys flight (drag, dropouts, glitches) rotated and shifted into the default cell."""
    from coreach.sim.placement import place_flight

    meta = {f["file"]: f for f in json.loads((REAL_BALL / "flights.json").read_text())}
    data = np.loadtxt(REAL_BALL / name, delimiter=",", skiprows=1)
    traj = place_flight(data[:, 0], data[:, 1:4], meta[name]["flight_start_s"])
    # It passes near the aim point 0.6 s after the release (the fit there bridges dropouts,
    # stale frames and offset runs, which the replayed samples keep).
    p, _ = traj.pose(0.1 + 0.6)
    assert np.linalg.norm(p - [0.62, 0.0, 0.52]) < 0.1
    s = run_scenario("throw", seed=0, object_trajectory=traj)
    assert s["success"]
    assert s["arrival_spread_s"] is not None and s["arrival_spread_s"] <= 0.02


# ---------------------------------------------------------------------------------------------
# The throw in a cell of other arms: grasps and aim from the cell's ready posture
# ---------------------------------------------------------------------------------------------
DUAL_PANDA = Path(__file__).resolve().parents[1] / "src/coreach/robots/assets/cells/dual_panda.toml"
DUAL_PANDA_CATCH = DUAL_PANDA.with_name("dual_panda_catch.toml")


def test_panda_hands_catch_the_fitted_rod_and_miss_the_papers():
    """The paper's grasps (0.8 m apart, the KUKAs' hand roll) ask a Panda's hands to turn and
    spread within the flight: they miss; the rod fitted to the catching posture is caught."""
    from coreach.sim.scenarios import default_rod

    papers = {"kind": "rod", "reaching_points": default_rod().reaching_points.tolist()}
    missed = run_scenario("throw", seed=0, config=ScenarioConfig(cell_file=DUAL_PANDA_CATCH, object=papers))
    caught = run_scenario("throw", seed=0, config=ScenarioConfig(cell_file=DUAL_PANDA_CATCH))
    assert not missed["success"]
    assert caught["success"]
    assert caught["joint_limit_violations"] == 0 and caught["arm_arm_contacts"] == 0


def test_the_panda_catching_posture_is_far_from_the_wrist_singularity_and_the_usual_one_is_not():
    """docs/robots.md, "Ready posture": the smallest singular value of the speed-scaled Jacobian
    (rotation rows x 0.2 m) at home, the Panda's usual pose turned to face +x against the
    catching posture of dual_panda_catch.toml."""
    from coreach.robots.cell_config import CellConfig

    def smallest(arm) -> float:
        J = arm.model.jacobian(np.array(arm.q_home)).copy()
        J[3:] *= 0.2
        return float(np.linalg.svd(J * arm.model.speed_limits[None, :], compute_uv=False)[-1])

    usual = CellConfig.from_toml(DUAL_PANDA).arms[0]
    catching = CellConfig.from_toml(DUAL_PANDA_CATCH).arms[0]
    assert smallest(usual) < 0.06 < 0.25 < smallest(catching)
