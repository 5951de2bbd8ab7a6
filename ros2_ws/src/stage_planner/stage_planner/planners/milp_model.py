"""One receding-horizon MESPP mixed-integer program (Asfora, Banfi & Campbell, RA-L 2020), solved by HiGHS.

Pure numpy + ``highspy``; no map objects here (see :mod:`stage_planner.planners.milp_planner` for the policy).

Time-expanded model over planning steps t = 1..h (t = 0 is now, fixed):

* robots: the paper's binary ``x[s, v, t]`` (robot s at v after move t, moving along the planning
  graph's closed neighbourhoods) is aggregated over the identical robots into integer arc flows
  ``f[(u, v), t]`` (robots moving u -> v at move t, u -> u = stay) with flow conservation, and
  ``y[v, t] = sum_u f[(u, v), t] = sum_s x[s, v, t]``: same feasible occupancies, same optimum,
  without the robot-permutation symmetry. Only nodes within t hops of a robot exist (exact pruning).
* ``psi[v, t]`` in [0, 1] (integral at every vertex of the x-polytope): some robot is at v at t,
  ``psi[v, t] <= y[v, t]`` (the paper's ``psi >= x`` half is implied: the objective only
  ever wants psi large).
* ``beta[v, t] >= 0``: unnormalised mass "target at v at t and not captured yet"; the predicted mass
  ``alpha[v, t] = sum_u Gamma[u, v] beta[u, t-1]`` (``beta[., 0]`` = current belief) is substituted,
  and the paper's big-M row zeroes it where a robot stands:
  ``beta[v, t] >= alpha[v, t] - M[v, t] psi[v, t]`` with the tight ``M[v, t] = (b0 Gamma^t)[v]``
  (an upper bound on alpha: captures only remove mass). Minimisation drives beta to its lower bound,
  so ``beta[v, t] = alpha[v, t] (1 - psi[v, t])`` exactly at the optimum.
* Capture mass by t: ``beta_c[t] = 1 - sum_v beta[v, t]`` (Gamma is row-stochastic).

Objective (documented exactly): maximise ``sum_{t=1..h} gamma^(t-1) beta_c[t]`` minus a tail term,
i.e. minimise ``sum_t gamma^(t-1) sum_v beta[v, t] + (tail_weight / N) sum_v D[v] y[v, h]``
where ``D[v]`` = mean hop distance (planning graph) from v to the no-capture mass ``M[., h]``. With
gamma = 1 the first sum is the expected capture time truncated at the horizon (E[min(tau, h)] =
sum_{t<h} P(tau > t)); the tail term breaks the tie "nothing capturable within h" by moving toward
the remaining mass.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import List, Optional, Sequence

import numpy as np

import highspy

MASS_EPS = 1e-9          # belief mass below this is treated as zero (keeps the LP well scaled)


@dataclass
class MilpSolution:
    """Result of :func:`solve_mespp`.

    first_nodes [N] int64 node of each robot after move 1 (None if no feasible solution was found),
    plan [N, h+1] int64 planned nodes (column 0 = now), status (HiGHS model status string),
    objective (the minimised value, nan if none), mip_gap, seconds (wall time of build + solve),
    num_cols, num_rows (model size after pruning).
    """

    first_nodes: Optional[np.ndarray]
    plan: Optional[np.ndarray]
    status: str
    objective: float
    mip_gap: float
    seconds: float
    num_cols: int
    num_rows: int


class _Builder:
    """Columns and sparse rows collected as triplets, then passed to HiGHS column-wise."""

    def __init__(self):
        self.cost: List[float] = []
        self.lo: List[float] = []
        self.hi: List[float] = []
        self.integer: List[bool] = []
        self.r_lo: List[float] = []
        self.r_hi: List[float] = []
        self.ri: List[int] = []
        self.ci: List[int] = []
        self.val: List[float] = []

    def col(self, cost: float, lo: float, hi: float, integer: bool) -> int:
        self.cost.append(cost)
        self.lo.append(lo)
        self.hi.append(hi)
        self.integer.append(integer)
        return len(self.cost) - 1

    def row(self, cols: Sequence[int], vals: Sequence[float], lo: float, hi: float) -> None:
        r = len(self.r_lo)
        self.r_lo.append(lo)
        self.r_hi.append(hi)
        self.ri.extend([r] * len(cols))
        self.ci.extend(cols)
        self.val.extend(vals)

    def lp(self) -> 'highspy.HighsLp':
        lp = highspy.HighsLp()
        nc, nr = len(self.cost), len(self.r_lo)
        lp.num_col_, lp.num_row_ = nc, nr
        lp.col_cost_ = np.asarray(self.cost, np.float64)
        lp.col_lower_ = np.asarray(self.lo, np.float64)
        lp.col_upper_ = np.asarray(self.hi, np.float64)
        lp.row_lower_ = np.asarray(self.r_lo, np.float64)
        lp.row_upper_ = np.asarray(self.r_hi, np.float64)
        ci = np.asarray(self.ci, np.int64)
        order = np.argsort(ci, kind='stable')
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = np.concatenate([[0], np.cumsum(np.bincount(ci, minlength=nc))]).astype(np.int32)
        lp.a_matrix_.index_ = np.asarray(self.ri, np.int32)[order]
        lp.a_matrix_.value_ = np.asarray(self.val, np.float64)[order]
        lp.integrality_ = [highspy.HighsVarType.kInteger if b else highspy.HighsVarType.kContinuous
                           for b in self.integer]
        return lp


def solve_mespp(gamma_mat: np.ndarray, belief: np.ndarray, positions: Sequence[int], nbrs: List[np.ndarray],
                dist: np.ndarray, horizon: int, discount: float = 1.0, tail_weight: float = 0.02,
                time_limit: float = 1.0, mip_gap: float = 0.01, threads: int = 1,
                seed: int = 0) -> MilpSolution:
    """Solve one MESPP instance.

    Args:
        gamma_mat: ``[n, n]`` row-stochastic target motion Γ (the team's knowledge).
        belief: ``[n]`` current target belief (already zero at robot nodes; need not be normalised).
        positions: ``[N]`` robot nodes now.
        nbrs: per node, the ``int`` array of neighbours in the planning graph (no self).
        dist: ``[n, n]`` hop distances on the planning graph (inf unreachable).
        horizon: h >= 1 planning steps.
        discount, tail_weight, time_limit (s), mip_gap (absolute, in
            expected capture steps: the objective's unit), threads, seed: see module docstring.
    """
    t0 = time.perf_counter()
    n, N, h = len(belief), len(positions), int(horizon)
    pos = np.asarray(positions, np.int64)
    b0 = np.clip(np.asarray(belief, np.float64), 0.0, None)
    # M[t] = b0 Γ^t: the no-capture mass, an upper bound on alpha/beta (the big-M per row)
    M = np.zeros((h + 1, n))
    M[0] = b0
    for t in range(1, h + 1):
        M[t] = M[t - 1] @ gamma_mat
    M[M < MASS_EPS] = 0.0
    reach = dist[pos]                                           # [N, n] hops from each robot
    bld = _Builder()
    tail_mass = M[h].sum()
    capped = np.minimum(dist, float(n))                          # unreachable mass counts n hops
    D = (capped @ M[h]) / tail_mass if tail_mass > 0 else np.zeros(n)

    # robot flow: robots are identical, so (instead of the paper's per-robot x[s, v, t], whose
    # permutation symmetry slows branch and bound badly) integer arc flows f[(u, v), t] = number of
    # robots moving u -> v at move t (v in N[u], u -> u = stay); y[v, t] = sum_u f[(u, v), t] is the
    # paper's sum_s x[s, v, t]. Flow conservation is totally unimodular; same optimum.
    near = reach.min(axis=0)                                    # [n] hops from the nearest robot
    count0 = np.bincount(pos, minlength=n)
    arcs = [dict() for _ in range(h + 1)]                       # arcs[t][(u, v)] = column
    into = [dict() for _ in range(h + 1)]                       # into[t][v] = [columns]
    for t in range(1, h + 1):
        tail_cost = (tail_weight / N) * D if t == h else None
        srcs = np.flatnonzero(count0 > 0) if t == 1 else np.flatnonzero(near <= t - 1)
        outof: dict = {}
        for u in srcs:
            for v in [int(u)] + nbrs[u].tolist():
                if near[v] > t:
                    continue
                c = bld.col(float(tail_cost[v]) if tail_cost is not None else 0.0, 0.0, float(N), True)
                arcs[t][(int(u), v)] = c
                into[t].setdefault(v, []).append(c)
                outof.setdefault(int(u), []).append(c)
        for u in srcs:  # out of u at t == into u at t-1 (robots now at t == 1)
            out = outof.get(int(u), [])
            if t == 1:
                bld.row(out, [1.0] * len(out), float(count0[u]), float(count0[u]))
            else:
                inc = into[t - 1].get(int(u), [])
                bld.row(out + inc, [1.0] * len(out) + [-1.0] * len(inc), 0.0, 0.0)

    # belief columns
    bcol = [dict() for _ in range(h + 1)]
    for t in range(1, h + 1):
        disc = discount ** (t - 1)
        for v in np.flatnonzero(M[t] > 0):
            bcol[t][int(v)] = bld.col(disc, 0.0, float(M[t][v]), False)
        for v, bc in bcol[t].items():
            robots = into[t].get(v, [])
            cols, vals = [bc], [1.0]
            if robots:  # psi[v,t] <= y[v,t] = sum_s x[s,v,t]
                pc = bld.col(0.0, 0.0, 1.0, False)
                bld.row([pc] + robots, [1.0] + [-1.0] * len(robots), -np.inf, 0.0)
                cols.append(pc)
                vals.append(float(M[t][v]))
            if t == 1:  # alpha[v,1] is a constant
                rhs = float(b0 @ gamma_mat[:, v])
            else:
                rhs = 0.0
                for u, uc in bcol[t - 1].items():
                    g = gamma_mat[u, v]
                    if g > 0:
                        cols.append(uc)
                        vals.append(-float(g))
            bld.row(cols, vals, rhs, np.inf)   # beta - alpha + M psi >= 0

    lp = bld.lp()
    hs = highspy.Highs()
    hs.setOptionValue('output_flag', False)
    hs.setOptionValue('threads', int(threads))
    hs.setOptionValue('time_limit', float(max(time_limit, 0.0)))
    hs.setOptionValue('mip_rel_gap', 0.0)
    hs.setOptionValue('mip_abs_gap', float(mip_gap))
    hs.setOptionValue('random_seed', int(seed))
    hs.passModel(lp)
    hs.run()
    status = hs.modelStatusToString(hs.getModelStatus())
    info = hs.getInfo()
    has_sol = info.primal_solution_status == highspy.kSolutionStatusFeasible
    sec = time.perf_counter() - t0
    if not has_sol:
        return MilpSolution(None, None, status, float('nan'), float('inf'), sec, lp.num_col_, lp.num_row_)
    fv = np.rint(np.asarray(hs.getSolution().col_value)).astype(np.int64)
    plan = np.zeros((N, h + 1), np.int64)
    plan[:, 0] = pos
    for t in range(1, h + 1):   # decompose the flow into robot paths (robots in index order)
        left = {a: int(fv[c]) for a, c in arcs[t].items() if fv[c] > 0}
        for s in range(N):
            u = int(plan[s, t - 1])
            nxt = [(a, k) for a, k in left.items() if a[0] == u and k > 0]
            if not nxt:        # cannot happen for a feasible flow; stay rather than fail
                plan[s, t] = u
                continue
            a = min(nxt)[0]
            left[a] -= 1
            plan[s, t] = a[1]
    return MilpSolution(plan[:, 1].copy(), plan, status, float(info.objective_function_value),
                        float(info.mip_gap), sec, lp.num_col_, lp.num_row_)
