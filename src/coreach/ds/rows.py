"""The planner tick's state blocks: the arrays the tick's compiled call reads and writes, grouped
so that it takes a few arguments instead of one per quantity.

A compiled call pays for each array argument it unboxes (~0.1 us warm, several times that with
the loop's cold caches), so the state a tick touches lives in a few blocks allocated once. The
objects that own the quantities (:class:`~coreach.ds.intercept_frame.InterceptFrame`,
:class:`~coreach.ds.virtual_object.VirtualObject`, :class:`~coreach.planner.Planner`) keep their
public attributes as views of their block, made once at construction, and the kernels
(``coreach.kernels.planner_tick``) take the same views of the blocks by these names. Every
view is C-contiguous and has the shape the quantity had as an array of its own.

Each layout is a start index per quantity and the block's size (plain ints: numba compiles them
as constants). Quaternions (w, x, y, z); a body's 12-state is ``[p, r, v, w]`` (position [m],
rotation chart [rad], linear velocity [m/s], angular velocity [rad/s]).

Intercept frame, one block (:data:`FRAME_SIZE`,):
    FRAME_CHAIN: the three lag stages (3, 6), each ``[origin [m], rotation vector relative to the
        target orientation [rad]]``, row after row.
    FRAME_TARGET: the target origin [m] and orientation (7,).
    FRAME_VALUES: the frame's 19 values: origin [m], velocity [m/s], acceleration [m/s^2],
        orientation, angular velocity [rad/s], angular acceleration [rad/s^2].

Virtual object, one block (:data:`VO_SIZE`,):
    VO_STATE: the VO's 12-state ``x`` (its origin: the reaching-point centroid) (12,).
    VO_ORIENTATION: its orientation ``q`` (4,).
    VO_DEVIATION: the summed deviation of the arms from their commands ``w`` (12,) (Eq. 1').

Attractor, one block (:data:`ATTRACTOR_SIZE`,), the planner's:
    ATTRACTOR_CENTROID: the reaching points' centroid in the object frame [m] (3,) (zero when it
        is the object's origin).
    ATTRACTOR_TARGET: ``x_Og`` ``[p, 0, v, w]`` then its derivative ``[v, w, a, alpha]`` (24,)
        (Eq. 1, 8).
    ATTRACTOR_ORIENTATION: the attractor's orientation (4,).

Planner, one block (ATTRACTOR_SIZE + 25 n_arms,) (:func:`planner_views`): the attractor block
above, then per arm, each part (n_arms, .) row after row: the grasp-symmetry axis in the
reaching point's frame (3) (zero without one), the measured arm row without the hand's twist
about it (16, ``coreach.ds.virtual_object.ARM_LAYOUT``), the measured rates ``[v, w]`` (6).

VO matrices (12 (36 + 12 n_arms) + 147 n_arms,) (:func:`vo_matrix_views`): the VO's implicit
step matrix (12, 36 + 12 n_arms), the arms' implicit steps (n_arms, 12, 12), the reaching
points relative to the VO origin in the object frame (n_arms, 3) [m].

The virtual object's whole block (:func:`vo_block_size`, :func:`vo_views`): the VO block, the
per-arm 12-states block, the per-arm orientations block (below) and the VO matrices, in that
order.

Per-arm 12-states, one block (2, n_arms, 12), first index:
    VIRTUAL_STATE: the virtual reaching points' 12-states ``x_V_j``.
    COMMAND: the arm commands' 12-states ``x_R_j`` (Eq. 3).

Per-arm orientations, one block (3, n_arms, 4), first index:
    VIRTUAL_ORIENTATION: the virtual reaching points' orientations.
    COMMAND_ORIENTATION: the commanded orientations.
    REACH_ORIENTATION: the reaching points' orientations in the object frame (constant).

Command ring of the lag-aware arm state (``coreach.LagAwareArmState``), one block
(capacity (1 + 13 n_arms),) of three contiguous parts in this order (:func:`ring_views`): the
commands' target times [s] (capacity,); their vectors (3, capacity, n_arms, 3), first index
    RING_POSITION: the commanded positions ``P`` [m],
    RING_VELOCITY: their velocities ``V`` [m/s],
    RING_ANGULAR_VELOCITY: the commanded angular velocities ``W`` [rad/s];
and their orientations ``Q`` (capacity, n_arms, 4).

Estimate of the lag-aware arm state, one block (4 + 7 n_arms,) (:func:`estimate_views`): the
online lag fit (4,) (``coreach.kernels.FIT_*``), then the state last fed to the planner, its
positions (n_arms, 3) [m] and its orientations (n_arms, 4).

The planner's whole state (:func:`planner_state_size`, :func:`planner_state_views`): the
intercept frame's block, the planner block and the virtual object's whole block, in that order,
one array that the planner's compiled tick takes as one argument.

The last four are sized by the arm count (and the ring by its capacity), so their parts'
starts are computed from the sizes, here and in the one kernel that takes each block whole
(``coreach.kernels.planner_tick``, ``coreach.kernels.lag_aware_step``), which the kernels'
tests check.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from typing import Any, TypeVar

import numpy as np

__all__ = [
    "deepcopy_keeping_views",
    "arrays_in",
    "same_view",
    "FRAME_CHAIN", "FRAME_TARGET", "FRAME_VALUES", "FRAME_SIZE",
    "VO_STATE", "VO_ORIENTATION", "VO_DEVIATION", "VO_SIZE",
    "ATTRACTOR_CENTROID", "ATTRACTOR_TARGET", "ATTRACTOR_ORIENTATION", "ATTRACTOR_SIZE",
    "VIRTUAL_STATE", "COMMAND", "ARM_STATES",
    "VIRTUAL_ORIENTATION", "COMMAND_ORIENTATION", "REACH_ORIENTATION", "ARM_ORIENTATIONS",
    "RING_POSITION", "RING_VELOCITY", "RING_ANGULAR_VELOCITY", "RING_VECTORS", "ring_views",
    "ESTIMATE_FIT", "estimate_views", "PLANNER_ARM_SIZE", "planner_views", "vo_matrix_views", "vo_block_size",
    "planner_state_size", "planner_state_views",
    "vo_views",
    "layout_columns",
]

#: Intercept frame: lag stages (3 x 6), target (7), values (19).
FRAME_CHAIN, FRAME_TARGET, FRAME_VALUES, FRAME_SIZE = 0, 18, 25, 44
#: Virtual object: 12-state, orientation, summed deviation.
VO_STATE, VO_ORIENTATION, VO_DEVIATION, VO_SIZE = 0, 12, 16, 28
#: Attractor: object-frame centroid, target and its rate (24), orientation.
ATTRACTOR_CENTROID, ATTRACTOR_TARGET, ATTRACTOR_ORIENTATION, ATTRACTOR_SIZE = 0, 3, 27, 31
#: Per-arm 12-states: virtual reaching points, commands (how many).
VIRTUAL_STATE, COMMAND, ARM_STATES = 0, 1, 2
#: Per-arm orientations: virtual reaching points, commands, reaching points in the object (how many).
VIRTUAL_ORIENTATION, COMMAND_ORIENTATION, REACH_ORIENTATION, ARM_ORIENTATIONS = 0, 1, 2, 3
#: Command ring's vectors: positions, velocities, angular velocities (how many).
RING_POSITION, RING_VELOCITY, RING_ANGULAR_VELOCITY, RING_VECTORS = 0, 1, 2, 3
#: Planner block: numbers per arm after the attractor (symmetry axis, twist-free row, rates).
PLANNER_ARM_SIZE = 3 + 16 + 6
#: Estimate block: the lag fit's entries (how many).
ESTIMATE_FIT = 4


def layout_columns(layout: Iterable[tuple[str, int]]) -> dict[str, slice]:
    """Each field's columns in a row of ``layout`` ((name, size) pairs in row order), e.g. the
    arm rows' :data:`coreach.ds.virtual_object.ARM_LAYOUT`."""
    columns, col = {}, 0
    for name, size in layout:
        columns[name] = slice(col, col + size)
        col += size
    return columns


def ring_views(ring: np.ndarray, n_arms: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The command ring block's parts as views: ``(times (capacity,), vectors (RING_VECTORS,
    capacity, n_arms, 3), Q (capacity, n_arms, 4))``; the capacity is the block's size over
    ``1 + 13 n_arms``."""
    cap = ring.shape[0] // (1 + (3 * RING_VECTORS + 4) * n_arms)
    end_vectors = cap + 3 * RING_VECTORS * cap * n_arms
    return ring[0:cap], ring[cap:end_vectors].reshape(RING_VECTORS, cap, n_arms, 3), ring[end_vectors:].reshape(cap, n_arms, 4)


def estimate_views(estimate: np.ndarray, n_arms: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The estimate block's parts as views: ``(fit (4,), positions (n_arms, 3), orientations
    (n_arms, 4))``."""
    end_p = ESTIMATE_FIT + 3 * n_arms
    return estimate[0:ESTIMATE_FIT], estimate[ESTIMATE_FIT:end_p].reshape(n_arms, 3), estimate[end_p:].reshape(n_arms, 4)


_T = TypeVar("_T")


def _attribute_values(obj: object) -> Iterable[tuple[str, Any]]:
    """The instance attributes of ``obj``: its ``__dict__`` or its ``__slots__`` (those set)."""
    if hasattr(obj, "__dict__"):
        return list(vars(obj).items())
    slots = [name for cls in type(obj).__mro__ for name in getattr(cls, "__slots__", ())]
    return [(name, getattr(obj, name)) for name in slots if hasattr(obj, name)]


def arrays_in(value: Any) -> Iterable[Any]:
    """What an attribute holds that may be an array: the value itself, or the values of a tuple,
    list or dict (the containers a class keeps its views in)."""
    if isinstance(value, dict):
        return tuple(value.values())
    return value if isinstance(value, (tuple, list)) else (value,)


def same_view(array: np.ndarray, block: np.ndarray, block_copy: np.ndarray) -> np.ndarray:
    """The view of ``block_copy`` that ``array`` is of ``block``: same offset, shape, strides and
    writability (``block_copy`` a copy of ``block``)."""
    offset = array.__array_interface__["data"][0] - block.__array_interface__["data"][0]
    view = np.ndarray(array.shape, array.dtype, buffer=block_copy, offset=offset, strides=array.strides)
    view.flags.writeable = array.flags.writeable
    return view


def deepcopy_keeping_views(obj: _T, memo: dict[int, Any]) -> _T:
    """:func:`copy.deepcopy` of ``obj`` (its ``__deepcopy__``) in which every array attribute
    that is a view of a block, and every array in a tuple, list or dict attribute, is the same
    view of the block's copy (one copy per block, shared through ``memo`` by all the objects
    copied with it).

    A plain deep copy gives each view an array of its own: the copy's compiled tick would then
    write its blocks while its attributes (and the output's views) kept the values of the moment
    of the copy, and a loop run from the copy would differ from one run from the original.
    """
    cls = type(obj)
    new = cls.__new__(cls)
    memo[id(obj)] = new
    attributes = _attribute_values(obj)
    for _, value in attributes:
        for array in arrays_in(value):
            base = array.base if isinstance(array, np.ndarray) else None
            if not isinstance(base, np.ndarray) or id(array) in memo:
                continue
            # One copy per block (the memo keeps it).
            memo[id(array)] = same_view(array, base, copy.deepcopy(base, memo))
    for name, value in attributes:
        object.__setattr__(new, name, copy.deepcopy(value, memo))
    return new


def planner_views(block: np.ndarray, n_arms: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The planner block's parts as views: ``(attractor (ATTRACTOR_SIZE,), symmetry axes
    (n_arms, 3), twist-free arm rows (n_arms, 16), measured rates (n_arms, 6))``."""
    end_axes = ATTRACTOR_SIZE + 3 * n_arms
    end_rows = end_axes + 16 * n_arms
    return (
        block[0:ATTRACTOR_SIZE], block[ATTRACTOR_SIZE:end_axes].reshape(n_arms, 3),
        block[end_axes:end_rows].reshape(n_arms, 16), block[end_rows:].reshape(n_arms, 6),
    )


def vo_matrix_views(block: np.ndarray, n_arms: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The VO matrices block's parts as views: ``(step matrix (12, 36 + 12 n_arms), arm steps
    (n_arms, 12, 12), reaching points (n_arms, 3))``."""
    width = 36 + 12 * n_arms
    end_step = 12 * width
    end_arms = end_step + 144 * n_arms
    return block[0:end_step].reshape(12, width), block[end_step:end_arms].reshape(n_arms, 12, 12), block[end_arms:].reshape(n_arms, 3)


def vo_block_size(n_arms: int) -> int:
    """Size of the virtual object's whole block for ``n_arms`` arms."""
    return VO_SIZE + ARM_STATES * 12 * n_arms + ARM_ORIENTATIONS * 4 * n_arms + 12 * (36 + 12 * n_arms) + 147 * n_arms


def vo_views(block: np.ndarray, n_arms: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The virtual object's whole block's parts as views: ``(VO block (VO_SIZE,), per-arm
    12-states (ARM_STATES, n_arms, 12), per-arm orientations (ARM_ORIENTATIONS, n_arms, 4), VO
    matrices (:func:`vo_matrix_views`))``."""
    end_states = VO_SIZE + ARM_STATES * 12 * n_arms
    end_orientations = end_states + ARM_ORIENTATIONS * 4 * n_arms
    return (
        block[0:VO_SIZE], block[VO_SIZE:end_states].reshape(ARM_STATES, n_arms, 12),
        block[end_states:end_orientations].reshape(ARM_ORIENTATIONS, n_arms, 4), block[end_orientations:],
    )


def planner_state_size(n_arms: int) -> int:
    """Size of the planner's whole state block for ``n_arms`` arms: the intercept frame's, the
    planner's and the virtual object's blocks."""
    return FRAME_SIZE + ATTRACTOR_SIZE + PLANNER_ARM_SIZE * n_arms + vo_block_size(n_arms)


def planner_state_views(block: np.ndarray, n_arms: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The planner's whole state block's parts as views: ``(intercept frame (FRAME_SIZE,),
    planner (ATTRACTOR_SIZE + 25 n_arms,), virtual object (vo_block_size(n_arms),))``."""
    end_planner = FRAME_SIZE + ATTRACTOR_SIZE + PLANNER_ARM_SIZE * n_arms
    return block[0:FRAME_SIZE], block[FRAME_SIZE:end_planner], block[end_planner:]
