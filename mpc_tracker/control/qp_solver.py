# SPDX-License-Identifier: Apache-2.0
"""The QP solver behind the MPC: a small interface, and OSQP as its one implementation.

:class:`~mpc_tracker.control.mpc.LtvMpc` lays its QP out once (the sparsity never changes)
and each step hands the solver new numbers: the linear cost, the bounds and the constraint
matrix's values in their fixed positions. A second solver is a new class here with the
same three calls (as Autoware's MPC has its ``QPSolverInterface``), not an edit of mpc.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import osqp
from scipy import sparse

from mpc_tracker.control.arrays import FloatArray

# Bounds at or beyond this are infinite (OSQP's OSQP_INFTY; what the MPC writes stays within).
INFINITY = float(osqp.constant("OSQP_INFTY"))


@dataclass(frozen=True)
class QuadraticProgram:
    """``min 1/2 z'Pz + q'z`` subject to ``l <= Az <= u``.

    ``cost_matrix`` holds the upper triangle of P, as OSQP expects.
    """

    cost_matrix: sparse.csc_matrix
    linear_cost: FloatArray
    constraint_matrix: sparse.csc_matrix
    lower: FloatArray
    upper: FloatArray


@dataclass(frozen=True)
class QpAnswer:
    """One solve: the solver's status text, the primal solution (None: none) and its cost."""

    status: str  # "solved", "solved inaccurate", "maximum iterations reached", ...
    solution: FloatArray | None
    iterations: int
    solve_time_s: float  # the solver's own time


class QpSolver(Protocol):
    """What the MPC needs of a solver set up with one QP's structure."""

    def solve(self, linear_cost: FloatArray, lower: FloatArray, upper: FloatArray,
              constraint_values: FloatArray, cost_values: FloatArray | None = None
              ) -> QpAnswer:
        """Solve with these numbers (same sparsity as at setup), warm-started.

        ``cost_values``: P's upper-triangle numbers when they changed (None: as before).
        """

    def update_settings(self, **settings: Any) -> None:
        """Change solver settings (iterations, tolerances) for the next solves."""


class OsqpSolver:
    """OSQP 1.x: set up once with the QP's structure, then updated in place each step."""

    def __init__(self, qp: QuadraticProgram, options: dict[str, Any]) -> None:
        self._osqp = osqp.OSQP()
        self._osqp.setup(qp.cost_matrix, qp.linear_cost, qp.constraint_matrix, qp.lower,
                         qp.upper, **options)
        # The extension object behind osqp.OSQP (osqp 1.x). Its update and solve are the
        # wrapper's calls without the wrapper's per-call Python (bounds clipped to
        # +-OSQP_INFTY, caches for derivatives, an info namespace built from every field):
        # about 30 us of a 0.2 ms step. The bounds written here stay within +-INFINITY, as
        # the wrapper ensures. Other osqp versions get the public calls.
        core = getattr(self._osqp, "_solver", None)
        needed = ("update_data_vec", "update_data_mat", "solve", "info", "solution")
        self.core = core if all(hasattr(core, name) for name in needed) else None

    def solve(self, linear_cost: FloatArray, lower: FloatArray, upper: FloatArray,
              constraint_values: FloatArray, cost_values: FloatArray | None = None
              ) -> QpAnswer:
        """Write the numbers into OSQP and solve (see :class:`QpSolver`)."""
        core = self.core
        if core is None:
            if cost_values is None:
                self._osqp.update(q=linear_cost, l=lower, u=upper, Ax=constraint_values)
            else:
                self._osqp.update(q=linear_cost, l=lower, u=upper, Ax=constraint_values,
                                  Px=cost_values)
            result = self._osqp.solve(raise_error=False)
            info, solution = result.info, result.x
        else:
            # OSQP also refuses vectors with some l > u (and then keeps the old q, l, u); the
            # MPC's rows never have one (speed rows [0, cap] with caps >= 0, symmetric rate
            # windows: test_mpc's test_every_qp_row_keeps_its_lower_end_below_its_upper...).
            core.update_data_vec(q=linear_cost, l=lower, u=upper)
            code = core.update_data_mat(P_x=cost_values, P_i=None, A_x=constraint_values,
                                        A_i=None)
            if code:  # OSQP refused the matrices (a KKT matrix not quasidefinite): no solve
                return QpAnswer(f"update refused ({code})", None, 0, 0.0)
            core.solve()
            info, solution = core.info, core.solution.x
        return QpAnswer(info.status, solution, int(info.iter), float(info.run_time))

    def update_settings(self, **settings: Any) -> None:
        """OSQP's update_settings (max_iter, eps_abs, eps_rel, ...)."""
        self._osqp.update_settings(**settings)
