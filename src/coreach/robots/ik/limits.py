"""coreach's own ``mink.Limit`` subclasses: collision clearance per step, joint acceleration.

Both produce rows ``G dq <= h`` on the joint displacement ``dq`` of one tick [rad], as every mink
limit does, and work with ``mink.solve_ik`` next to mink's ``ConfigurationLimit`` and
``VelocityLimit``. :class:`AccelerationLimit` is a :class:`BoxLimit`, which also hands its box
to :class:`~coreach.robots.ik.qp.TickQP` as bounds, and so does :class:`RangeLimit`, mink's
``ConfigurationLimit`` whose rows are a box.

Why :class:`ClearanceLimit` and not ``mink.CollisionAvoidanceLimit``: mink 1.3 bounds each
pair's row by ``gain (d - d_min) / dt``. The row multiplies the displacement ``dq``, not a speed,
so the bound should be ``gain (d - d_min)`` [m]: with mink's, at a 2 ms tick a pair may close 500
times more than its gap in one step, and arms driven towards each other go through the clearance
(``tests/test_ik_limits.py`` shows both). :class:`ClearanceLimit` keeps mink's pair selection and
its contact-normal rows and corrects the bound; below ``d_min`` the bound turns negative (up to
``max_push`` per step), which pushes the geoms apart again instead of only forbidding further
approach.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping, Sequence

import mink
import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._lazy import lazy_module
from coreach.exceptions import ConfigurationError

kernels = lazy_module("coreach.kernels")

__all__ = ["AccelerationLimit", "BoxLimit", "ClearanceLimit", "RangeLimit"]

Array = NDArray[np.float64]
GeomPairs = Sequence[tuple[Sequence[int | str], Sequence[int | str]]]


class ClearanceLimit(mink.Limit):
    r"""Collision avoidance between geom pairs, bounded per step.

    For every pair within ``detection_distance`` (distance ``d``, witness points ``p_1`` on the
    first geom and ``p_2`` on the second, unit normal ``n`` from ``p_1`` to ``p_2``), one row

    .. math::

        -n^T \left(J_2(p_2) - J_1(p_1)\right) \Delta q \le
        \max\left(\text{gain}\,(d - d_{min}),\ -\text{max\_push}\right)

    (for penetrating geoms, ``d < 0``, the witness points swap sides and so do the row's sign
    and the bound, ``-max_push``). ``J_i`` is the translational Jacobian of the point on its
    body. The bound is a displacement [m], whatever the tick ``dt``: a pair closes by at most a
    fraction ``gain`` of its remaining gap per step, so it approaches ``d_min`` geometrically and
    never crosses it to first order.

    Args:
        model: MuJoCo model.
        geom_pairs: Pairs of geom groups, as ``mink.CollisionAvoidanceLimit`` takes them; the
            geom pairs are selected by mink (no pair within one body or weld, none between a
            parent and a child body, contype/conaffinity respected).
        gain: Fraction in (0, 1] of the gap ``d - d_min`` a pair may close per step.
        minimum_distance: ``d_min`` [m] kept between the geoms of a pair.
        detection_distance: Pairs farther apart than this [m] get no row.
        max_push: Largest separating displacement [m] demanded per step from a pair inside
            ``d_min`` (``push = False`` turns it off: no further approach only).

    Attributes:
        geom_id_pairs: (n_pairs, 2) geom ids, sorted.
        push: Whether pairs inside ``d_min`` are pushed apart (see ``max_push``).
        active_pairs: Indices into ``geom_id_pairs`` of the rows of the last
            :meth:`compute_qp_inequalities` call.
        active_distances: Their distances [m].
        max_rows: The most rows a call can give (one per pair).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        geom_pairs: GeomPairs,
        gain: float = 0.5,
        minimum_distance: float = 0.04,
        detection_distance: float = 0.15,
        max_push: float = 0.002,
    ) -> None:
        if not 0.0 < gain <= 1.0:
            raise ConfigurationError("gain", gain, "a number in (0, 1]")
        if not detection_distance > minimum_distance:
            raise ConfigurationError(
                "detection_distance", detection_distance, f"a distance above {minimum_distance}"
            )
        if not max_push >= 0.0:
            raise ConfigurationError("max_push", max_push, "a distance >= 0 [m]")
        self.model = model
        self.gain = float(gain)
        self.minimum_distance = float(minimum_distance)
        self.detection_distance = float(detection_distance)
        self.max_push = float(max_push)
        self.push = True
        selected = mink.CollisionAvoidanceLimit(model, geom_pairs).geom_id_pairs
        self.geom_id_pairs: NDArray[np.int64] = np.array(
            sorted(selected), dtype=np.int64
        ).reshape(-1, 2)
        self.active_pairs: NDArray[np.int64] = np.zeros(0, dtype=np.int64)
        self.active_distances: Array = np.zeros(0)
        n_pairs = len(self.geom_id_pairs)
        self.max_rows = n_pairs
        # Per-pair buffers, one slot per pair at most: the witness segments and the translational
        # Jacobians of both witness points.
        self._fromto = np.zeros((n_pairs, 6))
        self._jac = np.zeros((2, 3, model.nv))  # the kernel's work space
        self._candidates = np.zeros(n_pairs, dtype=np.int64)
        # What a step without a pair in range returns (most steps: the arms apart).
        self._no_pairs: NDArray[np.int64] = np.zeros(0, dtype=np.int64)
        self._no_distances: Array = np.zeros(0)
        self._no_rows = mink.Constraint()
        self._G = np.zeros((n_pairs, model.nv))
        self._h = np.zeros(n_pairs)
        self._pair_list = [
            (int(g1), int(g2), int(model.geom_bodyid[g1]), int(model.geom_bodyid[g2]))
            for g1, g2 in self.geom_id_pairs
        ]
        # Per pair: its geoms (for mj_geomDistance), its bodies (n_pairs, 2) and its witness
        # segment's row of _fromto (a view made once).
        self._pair_geoms = [(g1, g2) for g1, g2, _, _ in self._pair_list]
        self._pair_bodies = np.array([(b1, b2) for _, _, b1, b2 in self._pair_list], dtype=np.int64)
        self._pair_bodies = self._pair_bodies.reshape(n_pairs, 2)
        self._fromto_rows = list(self._fromto)
        # The model's tree, as the rows' kernel takes it (MjModel's fields are views made anew
        # at each access).
        self._tree = (
            model.body_rootid, model.body_dofadr, model.body_dofnum, model.body_parentid,
            model.dof_parentid,
        )
        self._init_broadphase()
        self._broadphase_args: tuple | None = None
        self._broadphase_data: mujoco.MjData | None = None

    def _init_broadphase(self) -> None:
        """One bounding-volume test for every pair, as a point against a box: the centre of one
        geom against a box around the other, grown by the first geom's bounding sphere and the
        detection distance.

        For most pairs the box is the other geom's centre (zero size, any frame: the test is
        then bounding sphere against bounding sphere). For a box fixed to the world (a table) it
        is that box, in its own frame, because a sphere test with a table's large bounding
        sphere would let every pair through. A pair with a geom without a bounding sphere
        (a plane) always passes."""
        model = self.model
        g1, g2 = self.geom_id_pairs[:, 0], self.geom_id_pairs[:, 1]
        fixed_box = (model.geom_type == mujoco.mjtGeom.mjGEOM_BOX) & (
            model.body_weldid[model.geom_bodyid] == 0
        )
        rbound = model.geom_rbound
        box1 = fixed_box[g1] & ~fixed_box[g2] & (rbound[g2] > 0)
        box2 = fixed_box[g2] & ~fixed_box[g1] & (rbound[g1] > 0)
        is_box = box1 | box2
        # The geom tested as a point, and the one the box is around.
        self._point = np.where(box1, g2, g1)
        self._centre = np.where(box1, g1, g2)
        n = len(self.geom_id_pairs)
        # A box fixed to the world never moves: its frame is computed once.
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        self._rot = np.tile(np.eye(3), (n, 1, 1))
        self._half = np.zeros((n, 3))
        self._rot[is_box] = data.geom_xmat[self._centre[is_box]].reshape(-1, 3, 3)
        self._half[is_box] = model.geom_size[self._centre[is_box]]
        reach = rbound[self._point] + self.detection_distance
        reach = reach + np.where(is_box, 0.0, rbound[self._centre])
        unbounded = (rbound[g1] <= 0) | (rbound[g2] <= 0)
        self._reach2 = np.where(unbounded, np.inf, reach**2)

    def candidates(self, data: mujoco.MjData) -> NDArray[np.int64]:
        """Indices of the pairs whose bounding volumes are within the detection distance (the
        others cannot be; same answer as measuring every pair, for less work), ascending."""
        # One compiled pass over the pairs: a pair far apart costs a few flops, no Python.
        out = self._candidates
        m = kernels.broadphase(
            data.geom_xpos, self._point, self._centre, self._rot, self._half, self._reach2, out
        )
        return out[:m].copy()

    def distances(self, data: mujoco.MjData, pairs: NDArray[np.int64]) -> Array:
        """Distances [m] of the pairs ``pairs`` (indices into ``geom_id_pairs``), capped at the
        detection distance."""
        # No witness segment asked for (None): the same distance, a third cheaper.
        model, geoms, dmax = self.model, self._pair_geoms, self.detection_distance
        return np.array(
            [mujoco.mj_geomDistance(model, data, *geoms[k], dmax, None) for k in pairs.tolist()]
        )

    def clear_of(self, data: mujoco.MjData, pairs: NDArray[np.int64], floor: Array) -> bool:
        """Whether every pair ``pairs[k]`` (indices into ``geom_id_pairs``) is at least
        ``floor[k]`` [m] apart: ``(distances(data, pairs) >= floor).all()``, stopping at the
        first pair that is not."""
        model, geoms, dmax = self.model, self._pair_geoms, self.detection_distance
        for k, limit in zip(pairs.tolist(), floor.tolist()):
            g1, g2 = geoms[k]
            if not mujoco.mj_geomDistance(model, data, g1, g2, dmax, None) >= limit:
                return False
        return True

    def compute_qp_inequalities(
        self, configuration: mink.Configuration, dt: float
    ) -> mink.Constraint:
        """Rows ``G dq <= h`` of the pairs within the detection distance (see the class).

        ``dt`` [s] is not used: the bound is a displacement per step (the correction of mink's
        ``gain (d - d_min) / dt``).
        """
        m = self.write_qp_inequalities(configuration, dt, self._G, self._h)
        if m == 0:
            return self._no_rows
        return mink.Constraint(G=self._G[:m].copy(), h=self._h[:m].copy())

    def write_qp_inequalities(
        self, configuration: mink.Configuration, dt: float, G_out: Array, h_out: Array
    ) -> int:
        """:meth:`compute_qp_inequalities` written into the first rows of ``G_out``
        (:attr:`max_rows` or more, nv) and ``h_out``; returns how many rows there are."""
        del dt  # The point of this limit: the bound does not scale with 1 / dt.
        data = configuration.data
        # The broadphase's arguments, kept per MjData (most steps end with it: no pair near).
        args = self._broadphase_args
        if args is None or self._broadphase_data is not data:
            self._broadphase_data = data
            args = self._broadphase_args = (
                data.geom_xpos, self._point, self._centre, self._rot, self._half, self._reach2,
                self._candidates,
            )
        n_candidates = kernels.broadphase(*args)
        if n_candidates == 0:
            self.active_pairs, self.active_distances = self._no_pairs, self._no_distances
            return 0
        model, dmax, out = self.model, self.detection_distance, self._candidates
        # Per pair only what MuJoCo's collision must compute (distance, witness points); the
        # witness points' Jacobians and the rows are then formed for all pairs in one compiled
        # pass.
        # The pairs in range and their distances, their witness segments in the rows of fromto
        # in order.
        kept: list[int] = []
        distances: list[float] = []
        geoms, segments, cutoff = self._pair_geoms, self._fromto_rows, dmax - 1e-12
        for k in out[:n_candidates].tolist():
            g1, g2 = geoms[k]
            d = mujoco.mj_geomDistance(model, data, g1, g2, dmax, segments[len(kept)])
            if d >= cutoff:
                continue
            kept.append(k)
            distances.append(d)
        m = len(kept)
        if m == 0:
            self.active_pairs, self.active_distances = self._no_pairs, self._no_distances
            return 0
        self.active_pairs = np.array(kept, dtype=np.int64)
        self.active_distances = np.array(distances)
        bodies = self._pair_bodies.take(self.active_pairs, axis=0)
        # n^T (J_2 - J_1) is how fast the witness points move apart along the normal; the row
        # is its negative for separated geoms, itself for penetrating ones (the witness points
        # swap sides). Coincident witness points give no direction: any unit normal will do
        # (MuJoCo's mju_normalize3 takes the x axis). The Jacobians are mj_jac's, from the
        # motion axes and centres of mass mink's Configuration.update computed.
        floor = -self.max_push if self.push else 0.0
        kernels.clearance_jacobian_rows(
            self._fromto, self.active_distances, bodies, data.cdof, data.subtree_com, *self._tree,
            self.gain, self.minimum_distance, floor, self._jac, G_out[:m], h_out[:m],
        )
        return m


class BoxLimit(mink.Limit):
    """A ``mink.Limit`` that is a box on the joint displacement, ``lower <= dq <= upper``.

    Subclasses give :meth:`compute_qp_bounds`; :meth:`compute_qp_inequalities` turns it into
    mink's rows (``[I; -I] dq <= [upper; -lower]`` on the bounded dofs ``indices``), so the
    limit works with ``mink.solve_ik``, and :class:`~coreach.robots.ik.qp.TickQP` takes the box
    as it is.

    Args:
        model: MuJoCo model.
        indices: The bounded dofs (the others are ``-/+ inf``).
    """

    def __init__(self, model: mujoco.MjModel, indices: ArrayLike) -> None:
        self.indices: NDArray[np.int64] = np.asarray(indices, dtype=np.int64).reshape(-1)
        projection = np.eye(model.nv)[self.indices]
        self._G = np.vstack([projection, -projection])

    @abc.abstractmethod
    def compute_qp_bounds(
        self, configuration: mink.Configuration, dt: float
    ) -> tuple[Array, Array] | None:
        """The box ``(lower, upper)`` on every dof (nv,) [rad], ``-/+ inf`` where unbounded, or
        None (no limit this tick)."""

    def intersect_qp_bounds(
        self, configuration: mink.Configuration, dt: float, lower: Array, upper: Array
    ) -> None:
        """Intersect the box into the bounds ``lower, upper`` (nv,) [rad], in place (nothing if
        there is no limit this tick)."""
        box = self.compute_qp_bounds(configuration, dt)
        if box is not None:
            np.maximum(lower, box[0], out=lower)
            np.minimum(upper, box[1], out=upper)

    def compute_qp_inequalities(
        self, configuration: mink.Configuration, dt: float
    ) -> mink.Constraint:
        box = self.compute_qp_bounds(configuration, dt)
        if box is None or self.indices.size == 0:
            return mink.Constraint()
        lower, upper = box
        return mink.Constraint(
            G=self._G, h=np.concatenate([upper[self.indices], -lower[self.indices]])
        )


class AccelerationLimit(BoxLimit):
    r"""How fast joints may speed up from one tick to the next; slowing down is free.

    With the reference speeds ``qd_prev`` [rad/s] of the previous tick and the acceleration
    limits ``a_max`` [rad/s^2], the rows are

    .. math::

        \min(\dot q_{prev}, 0)\,dt - a_{max} dt^2 \le \Delta q \le
        \max(\dot q_{prev}, 0)\,dt + a_{max} dt^2,

    a box that always contains ``dq = 0`` (a joint may brake to rest at once, then start the
    other way at the limited rate). A symmetric limit makes a dead-beat IK overshoot a target it
    cannot brake for, and ring. No rows while no reference is set.

    Args:
        model: MuJoCo model.
        accelerations: Joint name -> ``a_max`` [rad/s^2] (hinge joints).
    """

    def __init__(self, model: mujoco.MjModel, accelerations: Mapping[str, float]) -> None:
        indices, limits = [], []
        for name, a_max in accelerations.items():
            value = float(a_max)
            if not value > 0.0:
                raise ConfigurationError(f"accelerations[{name!r}]", a_max, "a number > 0")
            indices.append(int(model.jnt_dofadr[model.joint(name).id]))
            limits.append(value)
        super().__init__(model, indices)
        self.limit: Array = np.array(limits)
        # a_max on every dof, inf where unlimited (the box is then -/+ inf).
        self._a_max = np.full(model.nv, np.inf)
        self._a_max[self.indices] = self.limit
        self._reach: tuple[float, Array] = (0.0, np.zeros(model.nv))
        self._box_lower, self._box_upper = np.empty(model.nv), np.empty(model.nv)
        self.reference: Array | None = None

    def set_reference(self, qd: ArrayLike | None) -> None:
        """The joint speeds of the previous tick (nv,) [rad/s], or None (no limit)."""
        self.reference = None if qd is None else np.array(qd, dtype=np.float64).reshape(-1)

    def compute_qp_bounds(
        self, configuration: mink.Configuration, dt: float
    ) -> tuple[Array, Array] | None:
        del configuration  # A box of the previous speeds only.
        return self._box(dt)

    def bounds(self, dt: float) -> tuple[Array, Array] | None:
        """The box ``(lower, upper)`` on the displacement of the limited dofs ``indices`` [rad]
        (see the class), or None while no reference is set."""
        box = self._box(dt)
        if box is None:
            return None
        return box[0][self.indices], box[1][self.indices]

    def reach(self, dt: float) -> Array:
        """``a_max dt^2`` (nv,) [rad], kept for the last ``dt``."""
        if self._reach[0] != dt:
            self._reach = (dt, self._a_max * (dt * dt))
        return self._reach[1]

    def _box(self, dt: float) -> tuple[Array, Array] | None:
        qd = self.reference
        if qd is None:
            return None
        # Kept buffers, as RangeLimit's: every caller reads the box before the next tick.
        lower, upper = self._box_lower, self._box_upper
        if lower.shape[0] != qd.shape[0]:
            lower, upper = np.empty(qd.shape[0]), np.empty(qd.shape[0])
            self._box_lower, self._box_upper = lower, upper
        kernels.acceleration_box(qd, dt, self.reach(dt), lower, upper)
        return lower, upper


class RangeLimit(mink.ConfigurationLimit, BoxLimit):
    r"""mink's ``ConfigurationLimit`` (joint ranges less ``min_distance_from_limits``) that also
    hands its rows over as the box they are.

    mink's rows ``[P; -P] dq <= [gain (q_max - q); gain (q - q_min)]`` on the limited dofs are
    the box

    .. math::

        -\text{gain}\,(q - q_{min}) \le \Delta q \le \text{gain}\,(q_{max} - q),

    which :meth:`compute_qp_bounds` computes in one compiled pass from mink's own attributes
    (``indices``, ``lower``, ``upper``, ``gain``): the same numbers the rows give as bounds,
    without mink building and :class:`~coreach.robots.ik.qp.TickQP` analysing them every tick.
    :meth:`compute_qp_inequalities` is mink's, so ``mink.solve_ik`` sees mink's limit.

    Args:
        model: MuJoCo model; its limited joints must be hinges or slides (a ball joint's bound
            is not a box).
        gain: mink's gain in (0, 1].
        min_distance_from_limits: mink's margin [rad] (or [m]) inside the ranges.

    Raises:
        ConfigurationError: A limited ball joint.
    """

    def __init__(
        self, model: mujoco.MjModel, gain: float = 0.95, min_distance_from_limits: float = 0.0
    ) -> None:
        mink.ConfigurationLimit.__init__(
            self, model, gain=gain, min_distance_from_limits=min_distance_from_limits
        )
        limited = [
            j for j in range(model.njnt)
            if model.jnt_limited[j] and int(model.jnt_type[j]) != int(mujoco.mjtJoint.mjJNT_FREE)
        ]
        box_types = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        for j in limited:
            if int(model.jnt_type[j]) not in box_types:
                raise ConfigurationError(
                    "model", model.joint(j).name, "limited hinge or slide joints only (a box)"
                )
        # Hinges and slides have one qpos and one dof each: mink's indices are their dofs, at
        # these qpos addresses (int64, as the kernels take them).
        by_dof = {int(model.jnt_dofadr[j]): int(model.jnt_qposadr[j]) for j in limited}
        self.dof_index = np.asarray(self.indices, dtype=np.int64).copy()
        self.qpos_index = np.array([by_dof[int(d)] for d in self.dof_index], dtype=np.int64)
        self._box_lower = np.empty(model.nv)
        self._box_upper = np.empty(model.nv)

    def compute_qp_bounds(
        self, configuration: mink.Configuration, dt: float
    ) -> tuple[Array, Array]:
        del dt  # A range does not depend on the step.
        lower, upper = self._box_lower, self._box_upper
        kernels.range_box(
            configuration.data.qpos, self.qpos_index, self.dof_index, self.lower, self.upper,
            float(self.gain), lower, upper,
        )
        return lower, upper
