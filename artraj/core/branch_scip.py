"""The branch program of eq. 10-12 as a SCIP model: the reference for :mod:`artraj.core.branch`.

Binary ``b_t``, ``s_t = 2 b_t - 1``, continuous ``beta`` (3K) and residuals
``e_t = m_t + s_t l_t v_t - G_t beta`` (3 per observed frame); the objective
``sum |e_t|^2 + sum p_t(s_t)`` enters through an epigraph variable so that
SCIP sees one convex quadratic constraint. SCIP solves it by spatial branch
and bound on the binaries with LP outer approximations; it is exact but slow,
which is why :func:`artraj.core.branch.solve_branches` exists. pyscipopt is an
optional (test) dependency, imported only when called.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .branch import BranchSolution, build_quadratic
from .candidates import Candidates


@dataclass(frozen=True, kw_only=True)
class ScipSolution(BranchSolution):
    """SCIP's answer as a :class:`artraj.core.branch.BranchSolution` (``lower_bound`` SCIP's dual bound,
    ``nodes`` its branch-and-bound nodes, ``capped`` when a limit stopped it), and SCIP's status."""

    status: str

    @property
    def dual_bound(self) -> float:
        """SCIP's name for ``lower_bound``."""
        return self.lower_bound


def solve_branches_scip(
    cand: Candidates,
    theta: np.ndarray,
    prior_plus: np.ndarray | None = None,
    prior_minus: np.ndarray | None = None,
    *,
    time_limit_s: float = 600.0,
    gap_limit: float = 1e-9,
) -> ScipSolution:
    """Solve eq. 10-12 (plus linear priors) with SCIP; value is recomputed exactly from the signs."""
    try:
        from pyscipopt import Model, quicksum
    except ImportError as exc:  # optional dependency
        raise ImportError("solve_branches_scip needs pyscipopt (pip install pyscipopt)") from exc
    t0 = time.perf_counter()
    q, obs = build_quadratic(cand, theta, prior_plus, prior_minus)
    n, p = len(obs), q.G.shape[2]
    model = Model("branch_eq10")
    model.hideOutput()
    model.setParam("limits/time", time_limit_s)
    model.setParam("limits/gap", gap_limit)
    model.setParam("limits/absgap", 0.0)
    b = [model.addVar(f"b{t}", vtype="B") for t in range(n)]
    beta = [model.addVar(f"beta{i}", lb=None, ub=None) for i in range(p)]
    z = model.addVar("z", lb=0.0, ub=None)
    res = []
    for t in range(n):
        for c in range(3):
            e = model.addVar(f"e{t}_{c}", lb=None, ub=None)
            lv = q.half[t] * q.ray[t, c]
            nz = np.flatnonzero(q.G[t, c])
            model.addCons(
                e == q.mid[t, c] - lv + 2 * lv * b[t] - quicksum(q.G[t, c, i] * beta[i] for i in nz)
            )
            res.append(e)
    model.addCons(z >= quicksum(e * e for e in res))
    prior = quicksum(q.prior_minus[t] + (q.prior_plus[t] - q.prior_minus[t]) * b[t] for t in range(n))
    model.setObjective(z + prior, "minimize")
    model.optimize()
    bits = np.array([model.getVal(v) > 0.5 for v in b])
    s = np.where(bits, 1.0, -1.0)
    value = float(q.energy(s[None])[0])
    sign = np.zeros(cand.n_frames, np.int8)
    sign[obs] = s.astype(np.int8)
    status = str(model.getStatus())
    return ScipSolution(sign=sign, value=value, lower_bound=float(model.getDualbound()), nodes=int(model.getNNodes()),
                        seconds=time.perf_counter() - t0, capped=status != "optimal", status=status)
