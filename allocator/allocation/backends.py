"""QP backends, chosen by name: ``daqp`` (default), ``osqp``, or any solver that
qpsolvers has installed (``quadprog``, ``clarabel``, ...).

A backend's ``solve`` never raises on a numerical failure: it returns a
:class:`QpSolution` whose ``status`` is a :class:`SolveStatus`: optimal, infeasible or error.

* ``daqp``: dense active-set, exact, ~12 us for this problem (notes/qp-solvers.md).
* ``osqp``: one persistent workspace (setup once with a fixed sparsity pattern,
  then ``update`` + warm-started ``solve``), tolerance tightened to 1e-9 since the
  default leaves several N m of error; no polishing (it prints from C).
* others: ``qpsolvers.solve_problem`` per call (conversion and setup each time:
  good for comparisons and tests, not for a 1 kHz loop).
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable
from enum import StrEnum
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

from allocator.allocation.problem import QpProblem
from allocator.errors import InputError, UnknownSolverError, shown
from allocator.extras import extra_of


class SolveStatus(StrEnum):
    """How a backend's solve ended."""

    OPTIMAL = "optimal"  #: solved; ``x`` is the solution
    INFEASIBLE = "infeasible"  #: the constraints admit no solution
    ERROR = "error"  #: the solver failed (numerics, settings, iteration limit)


class QpSolution(NamedTuple):
    """Outcome of one solve: ``x`` is None unless status is optimal."""

    x: NDArray[np.float64] | None
    status: SolveStatus
    iterations: int
    solve_time: float  # [s], the backend call alone
    detail: str = ""


def _keyword_names(function: Callable[..., Any], exclude: tuple[str, ...] = ()) -> set[str]:
    """Names of ``function``'s keyword parameters (empty if it has no signature)."""
    try:
        parameters = inspect.signature(function).parameters
    except (TypeError, ValueError):
        return set()
    return set(parameters) - set(exclude)


class DaqpBackend:
    """daqp's native dense interface; torque bounds are passed as simple bounds."""

    name = "daqp"

    def __init__(self, **settings: Any) -> None:
        import daqp

        self._solve = daqp.solve
        known = _keyword_names(daqp.solve, exclude=("H", "f", "A", "bupper", "blower", "sense"))
        unknown = sorted(set(settings) - known) if known else []
        if unknown:
            raise InputError(
                "solver_settings",
                f"unknown daqp setting {shown(unknown[0])}; known: {', '.join(sorted(known))}",
            )
        self.settings = settings
        self._key: tuple[int, int, int] | None = None

    def solve(
        self, problem: QpProblem, warm_start: NDArray[np.float64] | None = None
    ) -> QpSolution:
        n_ineq, n_eq = len(problem.h), len(problem.b)
        if n_eq:
            rows = np.ascontiguousarray(np.vstack([problem.G, problem.A]))
        else:
            rows = problem.G if problem.G.flags.c_contiguous else np.ascontiguousarray(problem.G)
        upper = np.concatenate([problem.ub, problem.h, problem.b])
        key = (len(problem.ub), n_ineq, n_eq)
        if key != self._key:  # the constant parts of the bounds and the row types
            self._key = key
            self._sense = np.zeros(len(upper), dtype=np.int32)
            self._sense[len(upper) - n_eq :] = 5  # equality rows
            self._no_lower = np.full(n_ineq, -1e30)
        lower = np.concatenate([problem.lb, self._no_lower, problem.b])
        sense = self._sense.copy()  # daqp writes the active set into it
        start = time.perf_counter()
        try:
            x, _, exitflag, info = self._solve(
                np.ascontiguousarray(problem.P),
                problem.q,
                rows,
                upper,
                lower,
                sense,
                **self.settings,
            )
        except Exception as exc:  # e.g. a setting of the wrong type: a status, not a raise
            return QpSolution(
                None, SolveStatus.ERROR, -1, time.perf_counter() - start, f"daqp: {exc}"
            )
        elapsed = time.perf_counter() - start
        iterations = int(info.get("iterations", -1))
        if exitflag == 1:
            return QpSolution(np.asarray(x, dtype=float), SolveStatus.OPTIMAL, iterations, elapsed)
        status = SolveStatus.INFEASIBLE if exitflag == -1 else SolveStatus.ERROR
        return QpSolution(None, status, iterations, elapsed, f"daqp exitflag {exitflag}")


OSQP_INFINITY = 1e30  #: osqp's infinity (OSQP_INFTY)


class OsqpBackend:
    """OSQP with one persistent workspace, warm-started every call.

    The sparsity pattern (full upper triangle of P; bounds, pyramid and equality
    rows of A) is fixed at the first call; later calls only update values. A
    problem of another shape (e.g. a changed option) re-runs the setup.
    """

    name = "osqp"
    DEFAULTS: ClassVar[dict] = dict(
        eps_abs=1e-9,
        eps_rel=1e-9,
        max_iter=20000,
        polishing=False,
        verbose=False,
        warm_starting=True,
    )

    def __init__(self, **settings: Any) -> None:
        import osqp
        import scipy.sparse as sparse

        self._osqp, self._sparse = osqp, sparse
        self.settings = {**self.DEFAULTS, **settings}
        self._solver: Any = None  # an osqp.OSQP workspace (osqp is untyped)
        self._shape: tuple[tuple[int, ...], int] | None = None
        if settings:  # check them now on a 1-variable problem, not at every solve
            one = sparse.csc_matrix(np.ones((1, 1)))
            try:
                osqp.OSQP().setup(one, np.zeros(1), one, -np.ones(1), np.ones(1), **self.settings)
            except Exception as exc:  # unknown names and bad values alike
                reason = str(exc) if len(str(exc)) > 3 else f"a bad value (osqp setup error {exc})"
                raise InputError(
                    "solver_settings", f"osqp rejects {shown(settings)}: {reason}"
                ) from None

    def _stack(
        self, problem: QpProblem
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        n = len(problem.q)
        matrix = np.vstack([np.eye(n), problem.G, problem.A])
        lower = np.concatenate([problem.lb, np.full(len(problem.h), -np.inf), problem.b])
        upper = np.concatenate([problem.ub, problem.h, problem.b])
        return matrix, lower, upper

    def _setup(
        self,
        problem: QpProblem,
        matrix: NDArray[np.float64],
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
    ) -> None:
        n = len(problem.q)
        rows, cols = np.triu_indices(n)
        # store every upper-triangle entry (explicit zeros too) so the pattern never changes
        order = np.lexsort((rows, cols))
        self._p_index = (rows[order], cols[order])
        p_csc = self._sparse.csc_matrix(
            (problem.P[self._p_index], (rows[order], cols[order])), shape=(n, n)
        )
        pattern = matrix != 0.0
        if len(problem.b):
            pattern[-len(problem.b) :] = True  # C^T entries change with the steering angles
        a_rows, a_cols = np.nonzero(pattern)
        order = np.lexsort((a_rows, a_cols))
        self._a_index = (a_rows[order], a_cols[order])
        a_csc = self._sparse.csc_matrix((matrix[self._a_index], self._a_index), shape=matrix.shape)
        self._solver = self._osqp.OSQP()
        self._solver.setup(p_csc, problem.q, a_csc, lower, upper, **self.settings)
        self._shape = (matrix.shape, len(problem.b))

    def discard(self) -> None:
        """Drop the workspace: the next solve sets it up afresh. Called after a failed
        solve, since a workspace that met absurd data (e.g. bounds near the largest
        float) keeps failing on good problems (its duals and step size are spoiled)."""
        self._solver = None

    def solve(
        self, problem: QpProblem, warm_start: NDArray[np.float64] | None = None
    ) -> QpSolution:
        matrix, lower, upper = self._stack(problem)
        start = time.perf_counter()
        # osqp reads |bounds| >= 1e30 as infinite and rejects (printing from C) a row whose
        # lower bound is then above its upper one: such a row cannot be met anyway
        if (
            np.any(lower >= OSQP_INFINITY)
            or np.any(upper <= -OSQP_INFINITY)
            or np.any(lower > upper)
        ):
            return QpSolution(
                None,
                SolveStatus.INFEASIBLE,
                0,
                time.perf_counter() - start,
                "osqp: bounds out of reach (a lower bound above +1e30 or an upper one below -1e30)",
            )
        try:
            if self._solver is None or self._shape != (matrix.shape, len(problem.b)):
                self._setup(problem, matrix, lower, upper)
            else:
                self._solver.update(
                    q=problem.q,
                    l=lower,
                    u=upper,
                    Px=problem.P[self._p_index],
                    Ax=matrix[self._a_index],
                )
            if warm_start is not None:
                self._solver.warm_start(x=warm_start)
            result = self._solver.solve(raise_error=False)
        except Exception as exc:  # the C library reports errors as exceptions
            self.discard()
            return QpSolution(
                None, SolveStatus.ERROR, -1, time.perf_counter() - start, f"osqp: {exc}"
            )
        elapsed = time.perf_counter() - start
        status = self._osqp.SolverStatus(result.info.status_val)
        if status == self._osqp.SolverStatus.OSQP_SOLVED:
            return QpSolution(
                np.array(result.x), SolveStatus.OPTIMAL, int(result.info.iter), elapsed
            )
        self.discard()
        infeasible = status in (
            self._osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
            self._osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE,
        )
        status = SolveStatus.INFEASIBLE if infeasible else SolveStatus.ERROR
        return QpSolution(None, status, int(result.info.iter), elapsed, f"osqp: {status.name}")


class QpsolversBackend:
    """Any qpsolvers backend by name, solved cold each call."""

    def __init__(self, name: str, **settings: Any) -> None:
        import qpsolvers

        self._qpsolvers = qpsolvers
        self.name = name
        self.settings = settings

    def solve(
        self, problem: QpProblem, warm_start: NDArray[np.float64] | None = None
    ) -> QpSolution:
        qp = self._qpsolvers.Problem(
            problem.P,
            problem.q,
            problem.G if len(problem.h) else None,
            problem.h if len(problem.h) else None,
            problem.A if len(problem.b) else None,
            problem.b if len(problem.b) else None,
            problem.lb,
            problem.ub,
        )
        start = time.perf_counter()
        try:
            solution = self._qpsolvers.solve_problem(
                qp, solver=self.name, initvals=warm_start, **self.settings
            )
        except Exception as exc:  # backends raise their own errors
            return QpSolution(
                None, SolveStatus.ERROR, -1, time.perf_counter() - start, f"{self.name}: {exc}"
            )
        elapsed = time.perf_counter() - start
        if solution.found and solution.x is not None and np.all(np.isfinite(solution.x)):
            return QpSolution(np.asarray(solution.x, dtype=float), SolveStatus.OPTIMAL, -1, elapsed)
        return QpSolution(
            None, SolveStatus.INFEASIBLE, -1, elapsed, f"{self.name}: no solution found"
        )


_NATIVE: dict[str, type[DaqpBackend | OsqpBackend]] = {"daqp": DaqpBackend, "osqp": OsqpBackend}


def available_backends() -> list[str]:
    """Names accepted by :func:`make_backend` on this installation."""
    import qpsolvers

    return sorted(set(_NATIVE) | set(qpsolvers.available_solvers))


#: what :func:`make_backend` returns
QpBackend = DaqpBackend | OsqpBackend | QpsolversBackend


def make_backend(name: str, **settings: Any) -> QpBackend:
    """A backend instance for ``name``.

    Raises:
        UnknownSolverError: the name is unknown or its package is not installed.
    """
    if not isinstance(name, str):
        raise UnknownSolverError(
            f"solver: must be a backend name; available: "
            f"{', '.join(available_backends())}. Got: {shown(name)}"
        )
    if name in _NATIVE:
        return _NATIVE[name](**settings)
    import qpsolvers

    if name in qpsolvers.available_solvers:
        return QpsolversBackend(name, **settings)
    known = {attr[: -len("_solve_qp")] for attr in dir(qpsolvers) if attr.endswith("_solve_qp")}
    hint = f" (qpsolvers supports it once installed: pip install {name})" if name in known else ""
    extra = extra_of(name)
    if extra is not None:  # e.g. quadprog, the tests' reference solver
        hint = f" (in the [{extra}] extra: pip install 'pcv-allocator[{extra}]')"
    raise UnknownSolverError(
        f"solver: unknown QP backend {shown(name)}{hint}; "
        f"available: {', '.join(available_backends())}"
    )
