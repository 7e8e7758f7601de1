"""The objective of one IK tick, ``H`` and ``c``, assembled from the tasks' public methods
(:class:`TickObjective`, the objective half of :class:`~coreach.robots.ik.qp.TickQP`; see
:mod:`coreach.robots.ik.qp` for the problem and how it reaches the solver)."""

from __future__ import annotations

from collections.abc import Sequence

import mink
import numpy as np
from numpy.typing import NDArray

from coreach._lazy import lazy_module

kernels = lazy_module("coreach.kernels")

__all__ = ["TickObjective"]

Array = NDArray[np.float64]


class TickObjective:
    """``H = W^T W + (damping + sum_i mu_i) I`` (nv, nv) and ``c = -W^T e`` (nv,) of the tasks'
    stacked weighted residuals, as ``mink.build_ik`` builds them.

    Args:
        nv: Number of degrees of freedom of the model.
        damping: Levenberg-Marquardt damping added to the Hessian's diagonal (mink's
            ``damping``).
        constant_tasks: Tasks whose Jacobian does not depend on the configuration (see
            :class:`~coreach.robots.ik.qp.TickQP`).

    Attributes:
        H, c: The objective of the tick (nv, nv), (nv,).
    """

    def __init__(self, nv: int, damping: float, constant_tasks: Sequence[mink.Task] = ()) -> None:
        self.nv = int(nv)
        self.damping = float(damping)
        self.H = np.zeros((nv, nv))
        self.c = np.zeros(nv)
        self._constant_tasks: list[mink.Task] = list(constant_tasks)
        # Built at the first set_objective (a Jacobian needs a configuration): the constant
        # Hessian (damping and the constant tasks' W^T W), and per constant task
        # (task, M = W^T diag(gain cost) (nv, k) or its diagonal (nv,) if it is diagonal,
        # gain cost (k,), lm_damping).
        self._H0: Array | None = None
        # The tasks' weighted residuals, stacked (rows, nv) and (rows,), kept from tick to tick.
        self._W = np.zeros((0, nv))
        self._e = np.zeros(0)
        self._constant_terms: dict[int, tuple[mink.Task, Array, Array, float]] = {}
        # The last task list of set_objective, if every task in it writes its residual or is
        # constant: (a copy of the list, per writing task (write, W rows, e rows), the constant
        # terms in order, W[:rows], e[:rows]). Ticks with the same tasks reuse it.
        self._plan: tuple | None = None

    def prepare_objective(self, configuration: mink.Configuration, tasks: Sequence[mink.Task]) -> None:
        """The objective's one-time set-up for ``tasks`` (see :meth:`TickQP.prepare`)."""
        if self._H0 is None:
            self._build_constant_objective(configuration)
        if self._plan is None or self._plan[0] != tasks:
            self._plan = self._task_plan(tasks)
        if not {id(task) for task in tasks} >= self._constant_terms.keys():
            raise ValueError("tasks: every constant task of the TickQP is expected among them")
        for task in tasks:
            prepare = getattr(task, "prepare", None)
            if prepare is not None:
                prepare(configuration)

    def _task_plan(self, tasks: Sequence[mink.Task]) -> tuple | None:
        """How :meth:`set_objective` stacks ``tasks`` (see ``_plan``), or None if one of them
        neither writes its residual nor is constant."""
        terms = self._constant_terms
        sizes = [
            0 if id(task) in terms else getattr(task, "k", 0)
            for task in tasks
            if id(task) in terms or hasattr(task, "write_qp_residual")
        ]
        if len(sizes) != len(tasks):
            return None
        rows = sum(sizes)
        if rows > self._e.shape[0]:
            self._grow(rows)
        W, e = self._W, self._e
        writers, constant, start = [], [], 0
        for task, k in zip(tasks, sizes):
            term = terms.get(id(task))
            if term is not None:
                constant.append(term)
                continue
            writers.append((task.write_qp_residual, W[start : start + k], e[start : start + k]))
            start += k
        return (list(tasks), writers, constant, W[:rows], e[:rows])

    def _grow(self, rows: int) -> tuple[Array, Array]:
        """The stacked residual buffers ``(W (rows, nv), e (rows,))`` or larger, the rows written
        so far kept."""
        W, e = np.zeros((rows, self.nv)), np.zeros(rows)
        W[: self._e.shape[0]] = self._W
        e[: self._e.shape[0]] = self._e
        self._W, self._e = W, e
        return W, e

    def _build_constant_objective(self, configuration: mink.Configuration) -> Array:
        """The constant Hessian ``damping I + sum W^T W`` of the constant tasks, and their
        terms of ``c``."""
        H0 = np.zeros((self.nv, self.nv))
        H0.flat[:: self.nv + 1] = self.damping
        for task in self._constant_tasks:
            cost = np.asarray(task.cost, dtype=np.float64)
            W = cost[:, None] * task.compute_jacobian(configuration)
            H0 += W.T @ W
            # c = -W^T (cost * -gain e) = (W^T diag(gain cost)) e.
            scale = task.gain * cost
            M = W.T * scale
            # A Jacobian with one non-zero per row and column, as mink.PostureTask's J = I,
            # makes M diagonal: M @ e is then the product by its diagonal, the same numbers
            # (the other terms add zeros) for a third of the cost.
            if M.shape[0] == M.shape[1]:
                diagonal = np.diag(M).copy()
                if not np.any(M - np.diag(diagonal)):
                    M = diagonal
            self._constant_terms[id(task)] = (task, M, scale, float(task.lm_damping))
        self._H0 = H0
        return H0

    def set_objective(self, configuration: mink.Configuration, tasks: Sequence[mink.Task]) -> None:
        """``H`` and ``c`` of the tasks at the configuration (see the module).

        Raises:
            ValueError: A constant task of this TickQP is not among ``tasks`` (its Gram block
                is part of the constant Hessian).
        """
        H0 = self._H0 if self._H0 is not None else self._build_constant_objective(configuration)
        plan = self._plan
        if plan is None or plan[0] != tasks:
            plan = self._plan = self._task_plan(tasks)
        if plan is not None and len(plan[2]) == len(self._constant_terms):
            self._planned_objective(configuration, H0, plan)
            return
        dense, constant = [], []
        mu = 0.0
        rows = 0  # the rows of the stacked residual (W, e) written so far
        W, e = self._W, self._e
        terms = self._constant_terms
        for task in tasks:
            term = terms.get(id(task))
            if term is not None:
                constant.append(term)
                continue
            write = getattr(task, "write_qp_residual", None)
            if write is not None:
                k = task.k
                if rows + k > e.shape[0]:
                    W, e = self._grow(rows + k)
                mu += write(configuration, W[rows : rows + k], e[rows : rows + k])
                rows += k
                continue
            residual = task.compute_qp_residual(configuration)
            if residual is None:
                dense.append(task.compute_qp_objective(configuration))
                continue
            k = residual[1].shape[0]
            if rows + k > e.shape[0]:
                W, e = self._grow(rows + k)
            W[rows : rows + k] = residual[0]
            e[rows : rows + k] = residual[1]
            mu += residual[2]
            rows += k
        if len(constant) != len(terms):
            raise ValueError("tasks: every constant task of the TickQP is expected among them")
        self._assemble(configuration, H0, W[:rows], e[:rows], mu, constant)
        for objective in dense:
            self.H += objective.H
            self.c += objective.c

    def _planned_objective(self, configuration: mink.Configuration, H0: Array, plan: tuple) -> None:
        """:meth:`set_objective` by its plan: the same operations in the same order, without
        looking the tasks up again."""
        _, writers, constant, W, e = plan
        mu = 0.0
        for write, W_task, e_task in writers:
            mu += write(configuration, W_task, e_task)
        self._assemble(configuration, H0, W, e, mu, constant)

    def _assemble(
        self, configuration: mink.Configuration, H0: Array, W: Array, e: Array, mu: float, constant: Sequence
    ) -> None:
        """``H = W^T W + mu I + H0`` and ``c = -W^T e`` from the stacked residual ``(W, e)``, then
        the constant tasks' terms (their Gram blocks are in ``H0``; each tick adds only their
        error's part of ``c`` and their Levenberg-Marquardt damping)."""
        H, c = self.H, self.c
        if e.shape[0]:
            # H = W^T W + mu I and c = -W^T e in one compiled pass.
            kernels.gram(W, e, mu, H, c)
            H += H0
        else:
            np.copyto(H, H0)
            H.flat[:: self.nv + 1] += mu
            c.fill(0.0)
        for task, M, scale, lm_damping in constant:
            error = task.compute_error(configuration)
            c += M * error if M.ndim == 1 else M @ error
            if lm_damping > 0.0:
                v = scale * error
                H.flat[:: self.nv + 1] += lm_damping * float(v @ v)
