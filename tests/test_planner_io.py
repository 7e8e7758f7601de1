"""The planner's input and output objects: one buffer behind the named fields, checks that
name the bad field, outputs that the caller cannot overwrite and snapshots that later ticks do
not change."""

import numpy as np
import pytest

from coreach import InvalidInputError, ShapeError
from coreach.planner_io import ARM_ROW_SIZE, MAX_INPUT, OBJECT_ROW_SIZE, PlannerInput, PlannerOutput
from coreach.state import ObjectState


def test_fields_are_views_of_the_rows_the_compiled_tick_reads() -> None:
    inp = PlannerInput(3)
    assert inp.object_row.shape == (OBJECT_ROW_SIZE,) and inp.arm_rows.shape == (3, ARM_ROW_SIZE)
    # Identity quaternions to start with: a zero one would be refused by the planner.
    assert np.array_equal(inp.object_orientation, [1.0, 0.0, 0.0, 0.0])
    assert np.array_equal(inp.arm_orientation, np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))
    inp.object_velocity[:] = [1.0, 2.0, 3.0]
    inp.arm_position[1] = [4.0, 5.0, 6.0]
    assert np.array_equal(inp.object_row[7:10], [1.0, 2.0, 3.0])
    assert np.array_equal(inp.arm_rows[1, 0:3], [4.0, 5.0, 6.0])


def test_assigning_a_field_copies_into_the_buffer_with_its_shape_checked() -> None:
    inp = PlannerInput(2)
    row = inp.object_row
    inp.object_position = [1.0, 2.0, 3.0]
    assert inp.object_row is row and np.array_equal(row[0:3], [1.0, 2.0, 3.0])
    with pytest.raises(ShapeError, match="^arm_velocity: "):
        inp.arm_velocity = np.zeros((3, 3))
    with pytest.raises(InvalidInputError, match="^n_arms: "):
        inp.n_arms = 4


def test_set_object_copies_every_object_field() -> None:
    state = ObjectState(
        position=np.array([1.0, 2.0, 3.0]),
        orientation=np.array([0.0, 1.0, 0.0, 0.0]),
        velocity=np.array([0.1, 0.2, 0.3]),
        acceleration=np.array([0.0, 0.0, -9.81]),
        angular_velocity=np.array([0.5, 0.0, 0.0]),
        angular_acceleration=np.array([0.0, 0.1, 0.0]),
    )
    inp = PlannerInput(1)
    inp.set_object(state)
    expected = np.concatenate([state.position, state.orientation, state.velocity, state.acceleration,
                               state.angular_velocity, state.angular_acceleration])
    assert np.array_equal(inp.object_row, expected)


def test_set_object_takes_any_state_like_fields_as_numpy_writes_do() -> None:
    """Fields the compiled copy does not take (float32, lists, a broadcast scalar) are copied as
    numpy writes copy them; a field that does not fit raises numpy's error."""
    from types import SimpleNamespace

    zero3 = np.zeros(3)
    state = SimpleNamespace(
        position=np.array([1.0, 2.0, 3.0], dtype=np.float32), orientation=[1.0, 0.0, 0.0, 0.0], velocity=0.5,
        acceleration=zero3, angular_velocity=zero3, angular_acceleration=zero3,
    )
    inp = PlannerInput(1)
    inp.set_object(state)  # type: ignore[arg-type]
    assert np.array_equal(inp.object_row[:10], [1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.5])
    state.orientation = np.zeros(3)
    with pytest.raises(ValueError):
        inp.set_object(state)  # type: ignore[arg-type]


def test_set_fills_the_object_and_the_arm_fields_in_one_call() -> None:
    rng = np.random.default_rng(2)
    state = ObjectState(
        position=rng.normal(size=3), orientation=np.array([0.0, 1.0, 0.0, 0.0]), velocity=rng.normal(size=3),
        acceleration=rng.normal(size=3), angular_velocity=rng.normal(size=3), angular_acceleration=rng.normal(size=3),
    )
    p, q, v, w = rng.normal(size=(3, 3)), rng.normal(size=(3, 4)), rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    one, fields = PlannerInput(3), PlannerInput(3)
    one.set(state, p, q, v, w)
    fields.set_object(state)
    fields.arm_position[:], fields.arm_orientation[:], fields.arm_velocity[:], fields.arm_angular_velocity[:] = p, q, v, w
    assert np.array_equal(one.object_row, fields.object_row) and np.array_equal(one.arm_rows, fields.arm_rows)
    assert np.array_equal(one.arm_orientation, q) and np.array_equal(one.arm_angular_velocity, w)


def test_set_names_the_arm_array_that_does_not_fit() -> None:
    inp, state = PlannerInput(2), ObjectState(position=np.zeros(3))
    good3, good4 = np.zeros((2, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    with pytest.raises(ShapeError, match="^arm_velocity: "):
        inp.set(state, good3, good4, np.zeros((3, 3)), good3)
    with pytest.raises(ShapeError, match="^arm_orientation: "):
        inp.set(state, good3, good3, good3, good3)
    with pytest.raises(InvalidInputError, match="^arm_angular_velocity: "):
        inp.set(state, good3, good4, good3, [["a", "b", "c"]] * 2)
    assert np.array_equal(inp.arm_orientation, good4)  # written before the bad field


@pytest.mark.parametrize("field", ["object_acceleration", "arm_angular_velocity", "arm_orientation"])
def test_the_first_bad_and_the_first_large_field_are_named(field: str) -> None:
    inp = PlannerInput(2)
    assert inp.first_bad_field() is None
    getattr(inp, field)[..., 0] = np.nan
    name, value = inp.first_bad_field()
    assert name == field and np.isnan(value).any()
    getattr(inp, field)[..., 0] = 2.0 * MAX_INPUT
    name, value = inp.first_large_field(MAX_INPUT)
    assert name == field and np.abs(value).max() == 2.0 * MAX_INPUT


def test_outputs_are_read_only_views_and_copies_are_snapshots() -> None:
    commands = np.zeros((2, 12))
    out = PlannerOutput(2, commands=commands)
    with pytest.raises(ValueError):
        out.position_next[0, 0] = 1.0
    commands[:, 0:3] = 1.0
    assert np.array_equal(out.position_next, np.ones((2, 3)))
    snapshot = out.copy()
    commands[:, 0:3] = 2.0
    assert np.array_equal(snapshot.position_next, np.ones((2, 3)))
    assert np.array_equal(out.position_next, np.full((2, 3), 2.0))


def test_commanded_acceleration_is_the_velocity_change_over_the_tick() -> None:
    commands, rates = np.zeros((1, 12)), np.zeros((1, 6))
    out = PlannerOutput(1, commands=commands, measured_rates=rates)
    out.dt = 0.002
    commands[0, 6:9] = [0.2, 0.0, 0.0]
    rates[0, 0:3] = [0.1, 0.0, 0.0]
    assert np.allclose(out.acceleration, [[50.0, 0.0, 0.0]])
    assert np.allclose(out.angular_acceleration, 0.0)


def test_set_object_copies_float64_fields_of_any_layout_from_any_state() -> None:
    """A state that is not an ObjectState with float64 fields, one of them strided, fills the
    same row as the ObjectState of the same values (the compiled copy's check is by type)."""
    from types import SimpleNamespace

    values = np.arange(40.0)
    fields = dict(
        position=values[0:6:2], orientation=np.array([0.5, 0.5, 0.5, 0.5]), velocity=values[6:9],
        acceleration=values[9:12], angular_velocity=values[12:15], angular_acceleration=values[15:18],
    )
    one, other = PlannerInput(2), PlannerInput(2)
    one.set_object(ObjectState(**fields))
    other.set_object(SimpleNamespace(**fields))  # type: ignore[arg-type]
    assert np.array_equal(one.object_row, other.object_row)
    assert np.array_equal(other.object_row[0:3], [0.0, 2.0, 4.0])
