"""The QP of one IK tick, built from mink's public task and limit methods and solved in one
compiled call (:func:`coreach.kernels.solve_qp`, a dual active-set method).

It is the problem ``mink.build_ik`` builds,

.. math::

    \\min_{\\Delta q} \\tfrac12 \\Delta q^T H \\Delta q + c^T \\Delta q
    \\quad \\text{s.t.} \\quad G \\Delta q \\le h,

with ``H = W^T W + (damping + sum_i mu_i) I`` and ``c = -W^T e`` from the tasks' weighted
residuals ``(W_i, e_i, mu_i)`` (``Task.compute_qp_residual``) and ``(G, h)`` stacked from the
limits' ``Limit.compute_qp_inequalities``. What differs is how it reaches the solver, because in
a 500 Hz loop the handling costs more than the solve (a few microseconds):

* the objective is assembled once per tick and shared by every problem of the relaxation ladder
  (which changes the limits, never the tasks). Its constant part is built once: the damping,
  and the Gram block ``W^T W`` of a task declared constant (one whose Jacobian does not depend on
  the configuration, ``mink.PostureTask``'s ``J = I``), of which each tick needs the error only;
* a row with one non-zero coefficient ``a dq_j <= b`` is a bound on one joint, ``dq_j <= b / a``
  or ``dq_j >= b / a``: the joint range, speed and acceleration boxes (six rows per joint) are
  intersected into the solver's bounds, which it handles at almost no cost, and only the other
  rows (collision avoidance) are general constraints. Each limit's row pattern (which rows are
  bounds, on which joint) is kept while its ``G`` stays the same, so a box is analysed once;
* a :class:`~coreach.robots.ik.limits.BoxLimit` hands its box over as it is, a limit declared
  constant (the speed box, ``-v_max dt <= dq <= v_max dt``) is computed once per ``dt``, and the
  collision rows, declared general, are passed without looking for bounds among them;
* the joint bounds of a problem, its constant limits' box (kept per ``dt``) intersected with
  the box of its :class:`~coreach.robots.ik.limits.RangeLimit` and of its
  :class:`~coreach.robots.ik.limits.AccelerationLimit` (from their public attributes), are
  computed in the QP's compiled call; a general limit with a ``write_qp_inequalities`` method
  (:class:`~coreach.robots.ik.limits.ClearanceLimit`) writes its rows straight into the QP's
  kept buffers;
* the QP is solved by a compiled dual active-set method (Goldfarb-Idnani,
  :func:`coreach.kernels.solve_qp`: exact once its active set is found, infeasibility proven)
  on buffers kept from tick to tick, in the call that computes the joint bounds
  (:func:`coreach.kernels.bounded_qp`) and, for the IK's step, in the call that also clips the
  solution into the bounds and takes the step (:func:`coreach.kernels.bounded_qp_step`,
  :meth:`TickQP.solve_step`).

:class:`~coreach.robots.ik.tasks.ArmTasks` builds the same objective as :meth:`TickQP.set_objective`
in one compiled call (:meth:`~coreach.robots.ik.tasks.ArmTasks.write_objective`), which
:class:`~coreach.robots.ik.solve.MultiArmIK` uses when it can.

The problem is the same, so its solution is the one ``mink.solve_ik`` returns (with daqp), to
daqp's tolerance (``tests/test_ik_qp.py``, ``tests/test_ik_solve.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import mink
import mujoco
import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module

from .limits import AccelerationLimit, BoxLimit, RangeLimit
from .objective import TickObjective
from .row_pattern import RowPattern

kernels = lazy_module("coreach.kernels")

__all__ = ["INF", "RowPattern", "TickQP"]

Array = NDArray[np.float64]

#: An absent bound.
INF = np.inf

# How a limit's rows reach the QP (TickQP._kind).
_CONSTANT = "constant"  # bounds and rows computed once per dt
_BOX = "box"  # a BoxLimit: its box as bounds
_GENERAL = "general"  # its rows as general rows
_ROWS = "rows"  # rows of one coefficient as bounds, the others as general rows
_WRITER = "writer"  # a general limit that writes its rows into the QP's own buffers

# How many time steps' rows a constant limit keeps: the period and a late tick's few periods.
_CONSTANT_STEPS = 6


_NO_VALUES = np.zeros(0)
# No joint range box: its (qpos, dof) addresses and (lower, upper) ranges, none of them.
_NO_RANGE = (np.zeros((2, 0), dtype=np.int64), np.zeros((2, 0)), 0.0)


class _Plan(NamedTuple):
    """How :meth:`TickQP.solve` handles a list of limits (kept per list): the list (a copy, to
    recognise it), its constant limits, whose box (2, nv) (lower, upper) and rows are kept per
    ``dt`` in ``boxes`` (with the acceleration limit's reach ``a_max dt^2`` at that ``dt``); the
    first RangeLimit's and AccelerationLimit's boxes, intersected with the constant box in one
    compiled call (``range_args``: its (qpos, dof) indices (2, k), (lower, upper) ranges (2, nq)
    and gain, or empty ones); every other
    limit with its kind, in order, and whether one of them has bounds (``bounded``)."""

    limits: list[mink.Limit]
    constant: list[mink.Limit]
    boxes: dict[float, tuple[Array, Array, Array, Array]]
    range_args: tuple
    acceleration_limit: AccelerationLimit | None
    others: list[tuple[str, mink.Limit]]
    bounded: bool


class TickQP(TickObjective):
    """The IK problem of one tick, solved by :func:`coreach.kernels.solve_qp`.

    Args:
        nv: Number of degrees of freedom of the model (the size of ``dq``).
        damping: Levenberg-Marquardt damping added to the Hessian's diagonal (mink's
            ``damping``).
        constant_limits: Limits whose rows depend on ``dt`` only, not on the configuration
            (``mink.VelocityLimit``: ``-v_max dt <= dq <= v_max dt``); their bounds are computed
            once per ``dt`` and reused (the last few ``dt`` are kept).
        general_limits: Limits whose rows are passed to the QP as general rows without looking
            for bounds among them (collision avoidance: new rows every tick, none a bound
            worth extracting).
        constant_tasks: Tasks whose Jacobian does not depend on the configuration
            (``mink.PostureTask``: ``J = I``) and whose cost, gain and ``lm_damping`` stay as
            they are: their weighted Jacobian ``W`` and Gram block ``W^T W`` are computed once
            (at :meth:`prepare` or the first :meth:`set_objective`), then each tick only their
            error ``e`` (the target may change), which enters as ``c -= W^T (cost * -gain * e)``.

    A task with a method ``write_qp_residual(configuration, jacobian_out, error_out) -> mu``
    and ``k`` rows (:class:`~coreach.robots.ik.tasks.GraspFrameTask`) writes its weighted
    residual straight into its rows of the stacked ``(W, e)``; the others' residuals are copied
    in.

    Call :meth:`set_objective` once per tick (the configuration and the task targets set), then
    :meth:`solve` for each set of limits to try; :meth:`prepare` does their one-time set-up
    beforehand.

    Attributes:
        H, c: The objective of the tick (nv, nv), (nv,).
        lower, upper: The bounds on ``dq`` (nv,) [rad] of the last :meth:`solve`, the
            intersection of the limits' single-joint rows (``-/+ INF`` for a joint without).
        exitflag: The solver's exit flag of the last :meth:`solve` (> 0: solved;
            :data:`coreach.kernels.qp.SOLVED`, ``INFEASIBLE``, ... in daqp's numbering).
    """

    def __init__(
        self,
        nv: int,
        damping: float,
        constant_limits: Sequence[mink.Limit] = (),
        general_limits: Sequence[mink.Limit] = (),
        constant_tasks: Sequence[mink.Task] = (),
    ) -> None:
        super().__init__(nv, damping, constant_tasks)
        self.exitflag = 0
        self._no_rows = np.zeros((0, nv))
        # The nv joint bounds, and the general rows' matrix and upper bounds (_reserve).
        # (Rows of one array: the QP's compiled call takes them as one argument.)
        self._bounds = np.array([np.full(nv, -INF), np.full(nv, INF)])
        self.lower, self.upper = self._bounds
        # solve_step's solution (each allocation costs a tick ~0.5 us).
        self._step_x = np.empty(nv)
        self._reserve(0)
        self._patterns: dict[int, RowPattern] = {}
        self._constant = {id(limit) for limit in constant_limits}
        self._general = {id(limit) for limit in general_limits}
        # id(limit) -> how its rows are handled: _CONSTANT, _BOX, _GENERAL or _ROWS. Every
        # limit seen is kept alive in _seen, so that no id is reused for another object.
        self._kinds: dict[int, str] = {}
        self._seen: list[mink.Limit] = [*constant_limits, *general_limits]
        # id(limit) -> {dt: (lower, upper, general G, general h)} of a constant limit, for the
        # last few time steps (a live loop's late tick covers several periods: the period's
        # entry stays for the ticks after it).
        self._constant_cache: dict[int, dict[float, tuple[Array, Array, Array, Array]]] = {}
        # id(limits) -> (a copy of the list, [(kind, limit)]) of the limit lists solve has seen.
        self._limit_plans: dict[int, _Plan] = {}
        self._last_plan: _Plan | None = None
        # The MjData whose qpos the problems pass, and that array (an MjData makes a new array
        # object at each field access; its memory stays as long as the data lives).
        self._data: mujoco.MjData | None = None
        self._qpos = np.zeros(0)

    def prepare(
        self,
        configuration: mink.Configuration,
        tasks: Sequence[mink.Task],
        limit_lists: Sequence[Sequence[mink.Limit]] = (),
        dt: float | None = None,
    ) -> None:
        """Do now the set-up that the first :meth:`set_objective` with ``tasks`` and the first
        :meth:`solve` with each list of ``limit_lists`` would do (~0.4 ms in all): the constant
        Hessian, how the tasks are stacked and how each limit's rows are handled, each task's
        own set-up (a task's ``prepare(configuration)``, if it has one), and, with ``dt`` [s],
        the constant limits' rows for it. Nothing of a tick's problem is computed: the results
        are those without it. Optional; call it before the clock starts.

        Raises:
            ValueError: A constant task of this TickQP is not among ``tasks``.
        """
        self.prepare_objective(configuration, tasks)
        for limits in limit_lists:
            plan = self._limit_plan(limits)
            if dt is not None:
                self._constant_box(plan, configuration, dt)

    def _reserve(self, rows: int) -> None:
        """Room for ``rows`` general rows ``A dq <= b``: their matrix and bounds."""
        self._A = np.zeros((rows, self.nv))
        self._row_upper = np.full(rows, INF)
        self._capacity = rows
        # The first m general rows, for each m.
        self._views = [(self._A[:m], self._row_upper[:m]) for m in range(rows + 1)]

    def _kind(self, limit: mink.Limit) -> str:
        """How the limit's rows are handled (decided once per limit)."""
        if id(limit) in self._constant:
            kind = _CONSTANT
        elif isinstance(limit, BoxLimit):
            kind = _BOX
        elif id(limit) in self._general:
            writes = hasattr(limit, "write_qp_inequalities") and hasattr(limit, "max_rows")
            kind = _WRITER if writes else _GENERAL
        else:
            kind = _ROWS
        self._kinds[id(limit)] = kind
        self._seen.append(limit)
        return kind

    def _limit_plan(self, limits: Sequence[mink.Limit]) -> _Plan:
        """The :class:`_Plan` of ``limits``, kept per list (the ladders of
        :class:`~coreach.robots.ik.solve.MultiArmIK` are the same lists every tick)."""
        plans = self._limit_plans
        plan = plans.get(id(limits))
        # A list's id may be reused by another list once it is gone: the plan is checked.
        if plan is not None and plan.limits == limits:
            return plan
        if len(plans) >= 32:
            plans.clear()
        constant, others = [], []
        range_limit: RangeLimit | None = None
        acceleration_limit: AccelerationLimit | None = None
        for limit in limits:
            kind = self._kinds.get(id(limit))
            kind = self._kind(limit) if kind is None else kind
            if kind is _CONSTANT:
                constant.append(limit)
            elif kind is _BOX and range_limit is None and isinstance(limit, RangeLimit):
                range_limit = limit
            elif kind is _BOX and acceleration_limit is None and isinstance(limit, AccelerationLimit):
                acceleration_limit = limit
            else:
                others.append((kind, limit))
        self._room(0, sum(limit.max_rows for kind, limit in others if kind is _WRITER))
        range_args: tuple = _NO_RANGE
        if range_limit is not None:
            range_args = (
                np.array([range_limit.qpos_index, range_limit.dof_index], dtype=np.int64),
                np.array([range_limit.lower, range_limit.upper], dtype=np.float64),
                float(range_limit.gain),
            )
        bounded = any(kind is _BOX or kind is _ROWS for kind, _ in others)
        plan = _Plan(list(limits), constant, {}, range_args, acceleration_limit, others, bounded)
        plans[id(limits)] = plan
        return plan

    def _constant_box(
        self, plan: _Plan, configuration: mink.Configuration, dt: float
    ) -> tuple[Array, Array, Array, Array]:
        """``(box, G, h, reach)`` of the plan's constant limits at ``dt``: their box (2, nv)
        (lower, upper) and their other rows, and the acceleration limit's reach, kept for the
        last few ``dt``."""
        box = np.array([np.full(self.nv, -INF), np.full(self.nv, INF)])
        lower, upper = box
        G_rows, h_rows = [self._no_rows], [np.zeros(0)]
        for limit in plan.constant:
            lo, up, G, h = self._constant_rows(limit, configuration, dt)
            np.maximum(lower, lo, out=lower)
            np.minimum(upper, up, out=upper)
            G_rows.append(G)
            h_rows.append(h)
        accel = plan.acceleration_limit
        reach = accel.reach(dt).copy() if accel is not None else _NO_VALUES
        entry = (box, np.concatenate(G_rows), np.concatenate(h_rows), reach)
        if len(plan.boxes) >= _CONSTANT_STEPS:
            plan.boxes.clear()
        plan.boxes[dt] = entry
        return entry

    def _add(
        self, limit: mink.Limit, G: Array, h: Array, lower: Array, upper: Array, rows: list
    ) -> None:
        """Intersect the bounds among the rows ``G dq <= h`` of ``limit`` into ``lower,
        upper`` (nv,); the other rows go to ``rows`` as ``(G, h)``."""
        pattern = self._patterns.get(id(limit))
        if pattern is None or not pattern.matches(G):
            pattern = RowPattern(G)
            self._patterns[id(limit)] = pattern
        pattern.add_bounds(h, lower, upper)
        general = pattern.general_rows
        if general.size == G.shape[0]:
            rows.append((G, h))
        elif general.size:
            rows.append((G[general], h[general]))

    def _constant_rows(
        self, limit: mink.Limit, configuration: mink.Configuration, dt: float
    ) -> tuple[Array, Array, Array, Array]:
        """``(lower, upper, G, h)`` of a constant limit: its bounds (nv,) and other rows."""
        cached = self._constant_cache.get(id(limit))
        if cached is None:
            cached = self._constant_cache[id(limit)] = {}
        entry = cached.get(dt)
        if entry is not None:
            return entry
        lower, upper = np.full(self.nv, -INF), np.full(self.nv, INF)
        rows: list[tuple[Array, Array]] = []
        constraint = limit.compute_qp_inequalities(configuration, dt)
        if not constraint.inactive:
            assert constraint.G is not None and constraint.h is not None
            self._add(limit, constraint.G, constraint.h, lower, upper, rows)
        G = np.vstack([r[0] for r in rows]) if rows else self._no_rows
        h = np.concatenate([r[1] for r in rows]) if rows else np.zeros(0)
        entry = (lower, upper, G, h)
        if len(cached) >= _CONSTANT_STEPS:
            cached.clear()
        cached[dt] = entry
        return entry

    def solve(
        self, configuration: mink.Configuration, limits: Sequence[mink.Limit], dt: float
    ) -> Array | None:
        """The step ``dq`` (nv,) [rad] minimising the objective under ``limits``, or None when
        the QP has no solution (infeasible limits) or a non-finite one.

        The solver meets its constraints to its tolerance (:data:`coreach.kernels.qp.PRIMAL_TOL`):
        the step is then clipped into the bounds, which it meets exactly.
        """
        x = self.solve_unclipped(configuration, limits, dt)
        # Into the bounds, which the solver meets to its tolerance only.
        return x if x is not None and kernels.clip_step(x, self.lower, self.upper) else None

    def solve_unclipped(
        self, configuration: mink.Configuration, limits: Sequence[mink.Limit], dt: float
    ) -> Array | None:
        """:meth:`solve` before the clip: the solver's solution (nv,) [rad] as it returns it,
        within :attr:`lower` and :attr:`upper` to its tolerance (clipped by the caller), or None
        if the QP has no solution."""
        x = np.empty(self.nv)
        self.exitflag = flag = kernels.bounded_qp(*self._problem(configuration, limits, dt), x)
        return x if flag > 0 else None

    def solve_step(
        self, configuration: mink.Configuration, limits: Sequence[mink.Limit], dt: float,
        q: Array, joint_index: NDArray[np.int64], joint_range: Array, step: Array, record: Array,
    ) -> Array | None:
        """:meth:`solve` and the IK's step from it in one compiled call
        (:func:`coreach.kernels.bounded_qp_step`): the solution clipped into the bounds, or None
        (no solution, or a non-finite one); with one, ``q_next = clip(q + dq[dof_adr],
        lower, upper)`` (n_arms, n_joints) [rad] into ``step[0]``, also written to the
        configuration's ``qpos[qpos_adr]`` (its kinematics not updated), and ``qd = (q_next - q)
        / dt`` into ``step[1]``; ``joint_index`` (2, n_arms, n_joints) holds the dof and qpos
        addresses ``dof_adr, qpos_adr`` (int64), ``joint_range`` the joint ranges ``lower,
        upper`` [rad], ``step`` is (2, n_arms, n_joints); ``record`` (the same shape, sharing no
        memory with ``q``) gets a second copy of ``q_next`` and ``qd`` (the IK's record of its
        command beside the result's). The solution returned is a buffer kept for the next call's
        (read it before)."""
        # The solution goes to a kept buffer: the IK reads it within its tick only.
        x = self._step_x
        self.exitflag = flag = kernels.bounded_qp_step(
            *self._problem(configuration, limits, dt), x, q, joint_index, joint_range, step, record
        )
        return x if flag > 0 else None

    def _problem(
        self, configuration: mink.Configuration, limits: Sequence[mink.Limit], dt: float
    ) -> tuple:
        """The arguments of :func:`coreach.kernels.bounded_qp` for ``limits``: the objective,
        the general rows (written into the kept buffers), the constant box (with the other
        limits' bounds, if the list has any), the range and acceleration boxes' numbers, and
        the rows :attr:`lower` and :attr:`upper` of one array for the joint bounds."""
        # The last call's plan if it is of the same limits (the IK's first rung, most ticks),
        # else the one kept per list (a list's id may be reused by another list once it is gone,
        # and a list may be changed in place: a plan is checked against its copy of the list).
        plan = self._last_plan
        if plan is None or plan.limits != limits:
            plan = self._limit_plans.get(id(limits))
            if plan is None or plan.limits != limits:
                plan = self._limit_plan(limits)
            self._last_plan = plan
        box = plan.boxes.get(dt)
        if box is None:
            box = self._constant_box(plan, configuration, dt)
        box, G, h, reach = box
        accel = plan.acceleration_limit
        qd = accel.reference if accel is not None else None
        # The general rows go to the rows of _A and their bounds to _row_upper (which may grow:
        # they are looked up anew); the other limits' bounds into a copy of the constant box
        # (min and max commute: the same bounds as intersected after the joint bounds).
        m = self._add_rows(G, h, 0) if h.shape[0] else 0
        if plan.bounded:
            box = box.copy()
        for kind, limit in plan.others:
            if kind is _WRITER:
                if m:
                    self._room(m, limit.max_rows)  # type: ignore[attr-defined]
                    m += limit.write_qp_inequalities(  # type: ignore[attr-defined]
                        configuration, dt, self._A[m:], self._row_upper[m:]
                    )
                else:
                    m = limit.write_qp_inequalities(  # type: ignore[attr-defined]
                        configuration, dt, self._A, self._row_upper
                    )
            elif kind is _BOX:
                intersect = limit.intersect_qp_bounds  # type: ignore[attr-defined]
                intersect(configuration, dt, box[0], box[1])
            else:
                constraint = limit.compute_qp_inequalities(configuration, dt)
                if constraint.inactive:
                    continue
                assert constraint.G is not None and constraint.h is not None
                if kind is _GENERAL:
                    m = self._add_rows(constraint.G, constraint.h, m)
                else:
                    m = self._add_bounds(limit, constraint.G, constraint.h, m, box[0], box[1])
        A, b = self._views[m]
        data = configuration.data
        if data is not self._data:
            self._data, self._qpos = data, data.qpos
        range_index, q_range, gain = plan.range_args
        return (
            self.H, self.c, A, b, box, self._qpos, range_index, q_range, gain,
            _NO_VALUES if qd is None else qd, _NO_VALUES if qd is None else reach, dt,
            self._bounds,
        )

    def _add_rows(self, G: Array, h: Array, m: int) -> int:
        """General rows ``G dq <= h`` after the ``m`` written so far; returns the new count."""
        k = h.shape[0]
        if k == 0:
            return m
        self._room(m, k)
        self._A[m : m + k] = G
        self._row_upper[m : m + k] = h
        return m + k

    def _room(self, m: int, k: int) -> None:
        """Room for ``k`` general rows after the first ``m`` (kept)."""
        if m + k > self._capacity:
            A, b = self._A[:m].copy(), self._row_upper[:m].copy()
            self._reserve(2 * (m + k))
            self._A[:m], self._row_upper[:m] = A, b

    def _add_bounds(
        self, limit: mink.Limit, G: Array, h: Array, m: int, lower: Array, upper: Array
    ) -> int:
        """Intersect the bounds among the rows ``G dq <= h`` of ``limit`` into ``lower, upper``;
        the other rows are general rows after the ``m`` written so far (see :meth:`_add`)."""
        rows: list[tuple[Array, Array]] = []
        self._add(limit, G, h, lower, upper, rows)
        for G_rows, h_rows in rows:
            m = self._add_rows(G_rows, h_rows, m)
        return m
