"""log.csv: exact column names, the recorder, the reader."""

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.sim.log import RunLog, log_columns, read_log


def test_columns_are_exactly_those_of_the_issue_for_two_arms():
    cols = log_columns(2)
    head = ["t", "gamma", "obj_px", "obj_py", "obj_pz", "obj_qw", "obj_qx", "obj_qy", "obj_qz", "vo_px", "vo_py", "vo_pz"]
    assert cols[:12] == head
    arm0 = (
        ["arm0_ee_px", "arm0_ee_py", "arm0_ee_pz", "arm0_ee_qw", "arm0_ee_qx", "arm0_ee_qy", "arm0_ee_qz"]
        + ["arm0_target_px", "arm0_target_py", "arm0_target_pz"]
        + ["arm0_virtual_px", "arm0_virtual_py", "arm0_virtual_pz"]
        + [f"arm0_q{k}" for k in range(7)]
        + [f"arm0_qd{k}" for k in range(7)]
    )
    assert cols[12 : 12 + len(arm0)] == arm0
    assert cols[12 + len(arm0) :] == [c.replace("arm0_", "arm1_") for c in arm0]
    assert len(cols) == len(set(cols)) == 12 + 2 * 27
    assert len(log_columns(3)) == 12 + 3 * 27


def test_rows_round_trip_through_csv(tmp_path):
    rng = np.random.default_rng(0)
    log = RunLog(2, capacity=16)
    rows = []
    for k in range(40):  # beyond the initial capacity: the table grows
        vals = dict(
            t=0.002 * k, gamma=rng.uniform(), p_obj=rng.normal(size=3), q_obj=[1.0, 0, 0, 0],
            p_vo=rng.normal(size=3), p_ee=rng.normal(size=(2, 3)), q_ee=np.tile([0.0, 1, 0, 0], (2, 1)),
            p_target=rng.normal(size=(2, 3)), p_virtual=rng.normal(size=(2, 3)),
            q_joints=rng.normal(size=(2, 7)), qd_joints=rng.normal(size=(2, 7)),
        )
        log.append(**vals)
        rows.append(vals)
    log.write_csv(tmp_path / "log.csv")
    back = read_log(tmp_path / "log.csv")
    assert list(back) == log_columns(2)
    assert np.allclose(back["t"], [r["t"] for r in rows])
    assert np.allclose(back["arm1_qd6"], [r["qd_joints"][1, 6] for r in rows], rtol=1e-8)
    assert np.allclose(back["arm0_virtual_py"], [r["p_virtual"][0, 1] for r in rows], rtol=1e-8)
    assert np.allclose(log.arm_block("ee_q")[:, 1], [[0, 1, 0, 0]] * 40)


def test_reader_refuses_a_file_that_is_not_a_log(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("x,y\n1,2\n")
    with pytest.raises(ConfigurationError, match="line 1"):
        read_log(path)


def test_a_tick_from_its_blocks_equals_the_same_tick_by_fields_past_the_growth():
    rng = np.random.default_rng(1)
    by_fields, by_blocks = RunLog(3, 6, capacity=16), RunLog(3, 6, capacity=16)
    for k in range(40):  # past two doublings of the table
        pose, vo = rng.normal(size=7), rng.normal(size=3)
        arms = (rng.normal(size=(3, 3)), rng.normal(size=(3, 4)), rng.normal(size=(3, 3)),
                rng.normal(size=(3, 3)), rng.normal(size=(3, 6)), rng.normal(size=(3, 6)))
        by_fields.append(0.002 * k, 0.1 * k, pose[:3], pose[3:], vo, *arms)
        by_blocks.append_tick(0.002 * k, 0.1 * k, pose, vo, arms)
        if k == 5:
            first = (pose.copy(), arms[5].copy())
    assert len(by_blocks) == 40
    assert np.array_equal(by_blocks.data, by_fields.data)
    # The rows written before the table grew are still there, in their columns.
    assert np.array_equal(by_blocks.data[5, 2:9], first[0])
    assert np.array_equal(by_blocks.arm_block("qd")[5], first[1])


def test_rows_written_in_place_are_kept_past_the_growth():
    """next_row hands out the next row, counted: what is written there stays after the table
    doubles."""
    log = RunLog(2, capacity=16)
    width = len(log.columns)
    for k in range(40):
        row = log.next_row()
        assert row.shape == (width,)
        row[:] = k
    assert len(log) == 40
    np.testing.assert_array_equal(log.data, np.repeat(np.arange(40.0)[:, None], width, axis=1))
