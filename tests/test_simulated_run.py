"""coreach.sim.simulated_run: one experiment's cell and closed loop, and its per-tick log."""

from __future__ import annotations

import numpy as np

from coreach.sim.config import ScenarioConfig
from coreach.sim.scenarios import experiment_object
from coreach.sim.simulated_run import SimulatedRun


def test_each_tick_logs_the_state_the_tick_left_behind():
    run = SimulatedRun("throw", 0, ScenarioConfig(), experiment_object("throw"), "ballistic", 0.5)
    q_home = run.cell.config.q_home
    run.world.reset(q_home, np.array([2.5, 0.0, 0.4]), np.array([1.0, 0.0, 0.0, 0.0]), carried=False,
                    v_object=np.array([-3.5, 0.0, 2.0]))
    run.start()
    run.run(0.02)
    log = run.log
    assert len(log) == 10 and np.allclose(log.column("t"), 0.002 * np.arange(10))
    # Before the planner starts, gamma, the VO and the virtual points are not defined.
    started = run.planner_started_at
    assert started is not None and 0.0 < started < 0.02
    before = log.column("t") < started
    assert np.isnan(log.column("gamma")[before]).all() and np.isnan(log.column("vo_px")[before]).all()
    assert np.isnan(log.arm_block("virtual_p")[before]).all()
    assert np.isfinite(log.column("gamma")[~before]).all() and np.isfinite(log.arm_block("virtual_p")[~before]).all()
    # The last row is the world as the last tick left it (no physics after it).
    row = log.data[-1]
    assert np.array_equal(row[2:9], run.world.object_qpos())
    state = run.robot.read_state()
    assert np.array_equal(log.arm_block("q")[-1], state.q)
    assert np.array_equal(log.arm_block("qd")[-1], state.qd)
    p_ee, q_ee = run.cell.ee_pose(run.world.data)
    assert np.array_equal(log.arm_block("ee_p")[-1], p_ee) and np.array_equal(log.arm_block("ee_q")[-1], q_ee)
    assert np.array_equal(log.arm_block("target_p")[-1], run.world.reaching_point_positions())
    # The object flew between the rows.
    assert log.column("obj_px")[-1] < log.column("obj_px")[0]
