"""The virtual cell's task log and judgement: a task that never started is judged a failure
saying so; the log outgrows its allocation without losing a row; a throw whose hands never
track is judged a failure at the throw's end."""

from __future__ import annotations

import numpy as np

from coreach.live.virtual_cell.task_log import TaskLog


def test_a_task_that_did_not_start_fails_saying_so(offline_virtual_cell):
    vc = offline_virtual_cell("throw", 0)
    log = TaskLog("throw", vc.world, 0.5, vc.dt, None, 0.5, lambda t: None)
    s = log.judge(0, None, 0)
    assert s == {"task": "throw", "seed": 0, "success": False, "reason": "the task did not start"}


def test_the_log_grows_past_its_allocation_and_the_judgement_reads_every_row(offline_virtual_cell):
    vc = offline_virtual_cell("throw", 0)
    dt = vc.dt
    log = TaskLog("throw", vc.world, 4 * dt, dt, None, 0.5, lambda t: None)
    q = vc.cell.q(vc.world.data)
    ends = [log.record(k * dt, None) for k in range(1, 61)]  # 60 rows; 20 allocated
    assert log.n == 60
    assert ends[:3] == [False] * 3 and all(ends[3:])  # over from its duration on
    s = log.judge(0, None, 3)
    assert s["ticks"] == 60 and s["success"] is False and "t_intercept" not in s
    assert s["mocap_frames_dropped"] == 3
    assert s["max_joint_speed_ratio"] == 0.0 and s["joint_limit_violations"] == 0
    assert np.array_equal(log._q[:60], np.broadcast_to(q, (60, *q.shape)))
    assert np.array_equal(log._t[:60], np.arange(1, 61) * dt)
