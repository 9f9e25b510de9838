"""Benchmark the minimum-time planner; run by hand, outside the test suite.

Usage (from the repo root, no installation needed)::

    python benchmarks/bench_planner.py              # full: N in {42, 84, 168, 336}, 5 runs
    python benchmarks/bench_planner.py --quick      # N in {42, 84}, 3 runs
    python benchmarks/bench_planner.py --runs 9     # more runs per figure
    python benchmarks/bench_planner.py --json       # one JSON object on stdout (table on stderr)
    python benchmarks/bench_planner.py --slsqp-fd   # also time SLSQP with finite differences

What it measures:

1. Whole missions. For ``paper_2d`` and ``paper_3d_v02``, each method ("accurate",
   "paper") and each N (plus N = 70 for ``paper_3d_v02``, the paper's N), one untimed
   warm-up ``plan_mission`` call, then ``--runs`` timed ones. Reported: the median IPOPT
   time summed over segments and starts (``plan.solve_time_s``), the median planning wall
   time (``plan.wall_time_s``: guesses, solves, replay checks), ``build_s`` = wall time of
   the warm-up call minus its IPOPT time (mostly building the cached CasADi NLP, plus one
   plan's non-IPOPT overhead, which the ``wall - solve`` of the timed runs shows), the
   planned time ``plan.total_time_s``, the starts and IPOPT iterations summed over
   segments, and the largest replay error (``max_replay_error_m``).

2. One segment against a SciPy baseline: Table II's q0 -> q1 at N = 84 (2D, Table I
   limits) in the paper's formulation exactly, i.e. unknowns xi = [t_f, U_1 .. U_N]
   (Eq. 21), states by explicit Euler X_{k+1} = X_k + h f(X_k, U_k), h = t_f / (N - 1)
   (Eq. 20, 22), X_N = X_f as equalities (Eq. 23d), V_min <= V_k <= V_max as inequalities
   on the interior nodes 2 .. N-1 (nodes 1 and N are fixed, so this is every node;
   Eq. 25) and the control bounds (Eq. 24) as variable bounds, solved by
   ``scipy.optimize.minimize(method="SLSQP")`` with analytic gradients. In 2D heading and
   speed are cumulative sums of the controls, so the Euler end state and its Jacobian
   (the forward sensitivity of the recursion) have closed, vectorised forms; the script
   checks that Jacobian against central differences and prints the discrepancy. SLSQP
   starts from the planner's own first start (the shortest Dubins path flown with the
   fastest speed law, ``planner.initial_guess.dubins_guess``), and no variable scaling.
   The planner side is ``planner.segment.solve_segment`` with method "paper" (IPOPT on the
   same NLP, same start) and "accurate" (RK4 multiple shooting). Times are medians of the
   solver call alone (``minimize`` / ``solve_time_s``); the speed ratio is
   SLSQP median / planner median.

3. Context: Python, CasADi, NumPy and SciPy versions and the CPU count. Figures are
   medians on a shared, noisy machine: compare orders of magnitude, not the last digit.

Targets are printed next to the figures, never asserted: ``paper_2d`` accurate N = 84
total IPOPT time <= 0.1 s, ``paper_3d_v02`` accurate N = 70 <= 1 s, and the planner
>= 10x faster than SLSQP on the segment. The exit status is 0 whether or not they are met.
Progress goes to stderr (``paper_3d_v02``, "paper", N = 336 takes minutes).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import casadi  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from planner import load_mission, plan_mission  # noqa: E402
from planner.dubins import dubins_candidates  # noqa: E402
from planner.initial_guess import dubins_guess  # noqa: E402
from planner.segment import solve_segment  # noqa: E402

MISSIONS = ("paper_2d", "paper_3d_v02")
METHODS = ("accurate", "paper")
NODES_FULL = (42, 84, 168, 336)
NODES_QUICK = (42, 84)
PAPER_NODES = {"paper_2d": 84, "paper_3d_v02": 70}  # always measured (Section V)
RUNS_FULL, RUNS_QUICK = 5, 3

SEGMENT_MISSION = "paper_2d"  # Table II, segment q0 -> q1
SEGMENT_NODES = 84
SEGMENT_TF_EXPECTED_S = 68.25
SLSQP_OPTIONS = {"maxiter": 1000, "ftol": 1e-10}

TARGET_2D_S = 0.1  # paper_2d, accurate, N = 84: total IPOPT time
TARGET_3D_S = 1.0  # paper_3d_v02, accurate, N = 70: total IPOPT time
TARGET_SPEEDUP = 10.0  # SLSQP median / planner median on the segment


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def median(values) -> float:
    return float(statistics.median(values))


# ---------------------------------------------------------------------------------------
# 1. Whole missions
# ---------------------------------------------------------------------------------------

def bench_mission(name: str, method: str, n_nodes: int, runs: int) -> dict:
    """Warm-up plan, then ``runs`` timed plans of mission ``name`` at N = ``n_nodes``."""
    mission = load_mission(name).with_nodes(n_nodes)
    log(f"[plan] {name} {method} N={n_nodes}: warm-up (builds the NLP)")
    warm = plan_mission(mission, method)
    build_s = warm.wall_time_s - warm.solve_time_s
    solve, wall, plans = [], [], []
    for r in range(runs):
        plan = plan_mission(mission, method)
        solve.append(plan.solve_time_s)
        wall.append(plan.wall_time_s)
        plans.append(plan)
        log(f"[plan] {name} {method} N={n_nodes}: run {r + 1}/{runs} "
            f"solve {plan.solve_time_s:.3f} s, wall {plan.wall_time_s:.3f} s")
    last = plans[-1]
    summary = last.summary()
    starts = [sum(s.starts for s in p.segments) for p in plans]
    return {
        "mission": name, "method": method, "n_nodes": n_nodes, "runs": runs,
        "segments": len(last.segments),
        "solve_s_median": median(solve), "wall_s_median": median(wall),
        "solve_s_runs": solve, "wall_s_runs": wall,
        "build_s": build_s, "warmup_wall_s": warm.wall_time_s,
        "total_time_s": last.total_time_s,
        "total_time_s_spread": max(p.total_time_s for p in plans)
        - min(p.total_time_s for p in plans),
        "starts": starts[-1], "starts_varied": len(set(starts)) > 1,
        "iterations": sum(s.iterations for s in last.segments),
        "all_success": all(s.success for p in plans for s in p.segments),
        "max_replay_error_m": summary["max_replay_error_m"],
        "max_bound_violation": summary["max_bound_violation"],
    }


# ---------------------------------------------------------------------------------------
# 2. One segment: SLSQP on the paper's formulation vs the planner
# ---------------------------------------------------------------------------------------

class EulerSegmentNLP:
    """The paper's segment NLP (Eq. 20-25) in 2D, for SciPy, with analytic Jacobians.

    Unknowns w = [t_f, U_1 .. U_N], U_k = (psi_dot_k, V_dot_k) interleaved (Eq. 21);
    U_N does not enter the recursion (Eq. 22 runs k = 1 .. N-1), as in the paper.
    With a_k = psi_dot_k, b_k = V_dot_k, K = N - 1 and h = t_f / K, Euler gives
    psi_k = psi_1 + h sum_{j<k} a_j, V_k = V_1 + h sum_{j<k} b_j and
    x_N = x_1 + h sum_{k<N} V_k cos psi_k (y with sin), so the end state and its
    sensitivities are cumulative sums.
    """

    def __init__(self, x0: np.ndarray, xf: np.ndarray, limits, n_nodes: int,
                 max_interval_s: float, ulb: np.ndarray, uub: np.ndarray) -> None:
        self.x0, self.xf, self.n = np.asarray(x0, float), np.asarray(xf, float), n_nodes
        self.k = n_nodes - 1
        self.vmin, self.vmax = limits.speed_min_m_s, limits.speed_max_m_s
        self.size = 1 + 2 * n_nodes
        lo = np.concatenate([[1e-3], np.tile(ulb, n_nodes)])
        hi = np.concatenate([[max_interval_s * self.k], np.tile(uub, n_nodes)])
        self.lower, self.upper = lo, hi
        self.bounds = list(zip(lo, hi, strict=True))
        # dV_i / db_j = h for j < i, interior nodes i = 2 .. N-1 (0-based 1 .. N-2).
        self._lower_tri = np.tril(np.ones((n_nodes, self.k)), -1)[1:n_nodes - 1]
        self._ia = np.arange(self.k) * 2 + 1  # columns of a_1 .. a_K in w
        self._ib = self._ia + 1               # columns of b_1 .. b_K

    def _nodes(self, w: np.ndarray):
        tf, u = w[0], w[1:].reshape(self.n, 2)
        h = tf / self.k
        p = np.concatenate([[0.0], np.cumsum(u[: self.k, 0])])
        q = np.concatenate([[0.0], np.cumsum(u[: self.k, 1])])
        return h, p, q, self.x0[2] + h * p, self.x0[3] + h * q

    def states(self, w: np.ndarray) -> np.ndarray:
        """All N node states [x, y, psi, V] by the Euler recursion (Eq. 22)."""
        h, _, _, psi, v = self._nodes(w)
        k = self.k
        x = self.x0[0] + h * np.concatenate([[0.0], np.cumsum(v[:k] * np.cos(psi[:k]))])
        y = self.x0[1] + h * np.concatenate([[0.0], np.cumsum(v[:k] * np.sin(psi[:k]))])
        return np.column_stack([x, y, psi, v])

    @staticmethod
    def objective(w: np.ndarray) -> float:
        return float(w[0])

    def objective_grad(self, w: np.ndarray) -> np.ndarray:
        g = np.zeros(self.size)
        g[0] = 1.0
        return g

    def eq(self, w: np.ndarray) -> np.ndarray:
        """X_N - X_f (Eq. 23d)."""
        return self.states(w)[-1] - self.xf

    def eq_jac(self, w: np.ndarray) -> np.ndarray:
        h, p, q, psi, v = self._nodes(w)
        k = self.k
        c, s, vk, pk, qk = np.cos(psi[:k]), np.sin(psi[:k]), v[:k], p[:k], q[:k]

        def tail(t):  # tail(t)_j = sum_{k > j} t_k
            return t.sum() - np.cumsum(t)

        jac = np.zeros((4, self.size))
        jac[0, self._ia] = -h * h * tail(vk * s)
        jac[0, self._ib] = h * h * tail(c)
        jac[1, self._ia] = h * h * tail(vk * c)
        jac[1, self._ib] = h * h * tail(s)
        jac[2, self._ia] = h
        jac[3, self._ib] = h
        # d/dt_f = (1/K) d/dh, with d psi_k/dh = p_k and d V_k/dh = q_k.
        jac[0, 0] = ((vk * c).sum() + h * (qk * c - vk * s * pk).sum()) / k
        jac[1, 0] = ((vk * s).sum() + h * (qk * s + vk * c * pk).sum()) / k
        jac[2, 0] = p[k] / k
        jac[3, 0] = q[k] / k
        return jac

    def ineq(self, w: np.ndarray) -> np.ndarray:
        """[V_k - V_min, V_max - V_k] >= 0 on the interior nodes (Eq. 25)."""
        v = self._nodes(w)[4][1:self.n - 1]
        return np.concatenate([v - self.vmin, self.vmax - v])

    def ineq_jac(self, w: np.ndarray) -> np.ndarray:
        h, _, q, _, _ = self._nodes(w)
        jac = np.zeros((self.n - 2, self.size))
        jac[:, 0] = q[1:self.n - 1] / self.k
        jac[:, self._ib] = h * self._lower_tri
        return np.vstack([jac, -jac])

    def jacobian_check(self, w: np.ndarray, rel_step: float = 1e-7) -> float:
        """Largest |analytic - central difference| over both constraint Jacobians."""
        analytic = np.vstack([self.eq_jac(w), self.ineq_jac(w)])
        numeric = np.zeros_like(analytic)
        for i in range(self.size):
            d = np.zeros(self.size)
            d[i] = rel_step * max(1.0, abs(w[i]))
            plus = np.concatenate([self.eq(w + d), self.ineq(w + d)])
            minus = np.concatenate([self.eq(w - d), self.ineq(w - d)])
            numeric[:, i] = (plus - minus) / (2 * d[i])
        return float(np.abs(analytic - numeric).max())

    def solve(self, w0: np.ndarray, analytic: bool = True):
        """SLSQP from w0; returns (OptimizeResult, seconds in ``minimize``)."""
        cons = [{"type": "eq", "fun": self.eq}, {"type": "ineq", "fun": self.ineq}]
        if analytic:
            cons[0]["jac"], cons[1]["jac"] = self.eq_jac, self.ineq_jac
        t0 = time.perf_counter()
        res = minimize(self.objective, w0, jac=self.objective_grad if analytic else None,
                       method="SLSQP", bounds=self.bounds, constraints=cons,
                       options=SLSQP_OPTIONS)
        return res, time.perf_counter() - t0


def _slsqp_start(model, start, end, limits, n_nodes: int, nlp: EulerSegmentNLP) -> np.ndarray:
    """The planner's first start: the shortest Dubins path (cf. segment._dubins_guesses)."""
    radius = limits.speed_max_m_s / limits.heading_rate_max_rad_s
    paths = dubins_candidates((start.x_m, start.y_m, start.heading_rad),
                              (end.x_m, end.y_m, end.heading_rad), radius)
    guess = dubins_guess(model, start.state(model), end.state(model), limits, n_nodes,
                         paths[0])
    u = np.vstack([guess.controls, guess.controls[-1:]])  # U_N repeats U_{N-1}
    return np.clip(np.concatenate([[guess.tf], u.reshape(-1)]), nlp.lower, nlp.upper)


def _slsqp_runs(nlp: EulerSegmentNLP, w0: np.ndarray, runs: int, analytic: bool) -> dict:
    label = "analytic" if analytic else "finite-difference"
    times, res = [], None
    for r in range(runs):
        res, elapsed = nlp.solve(w0, analytic)
        times.append(elapsed)
        log(f"[segment] SLSQP ({label}) run {r + 1}/{runs}: {elapsed:.3f} s, "
            f"t_f {res.x[0]:.4f} s, success {res.success}")
    assert res is not None
    states = nlp.states(res.x)
    v_int = states[1:-1, 3]
    return {
        "gradients": label,
        "solve_s_median": median(times), "solve_s_runs": times,
        "time_s": float(res.x[0]), "success": bool(res.success),
        "message": str(res.message), "iterations": int(res.nit),
        "function_evaluations": int(res.nfev),
        "end_error_max": float(np.abs(nlp.eq(res.x)).max()),
        "speed_bound_violation_m_s": float(max(0.0, nlp.vmin - v_int.min(),
                                               v_int.max() - nlp.vmax)),
    }


def bench_segment(runs: int, slsqp_fd: bool) -> dict:
    """SLSQP (paper's Eq. 20-25) vs the planner's solve_segment on Table II q0 -> q1."""
    mission = load_mission(SEGMENT_MISSION)
    model, limits = mission.model, mission.limits
    start, end = mission.configurations[0], mission.configurations[1]
    n = SEGMENT_NODES
    ulb, uub = model.control_bounds(limits)
    nlp = EulerSegmentNLP(start.state(model), end.state(model), limits, n,
                          mission.max_interval_s, ulb, uub)
    w0 = _slsqp_start(model, start, end, limits, n, nlp)
    jac_err = nlp.jacobian_check(w0)
    log(f"[segment] analytic Jacobian vs central differences at the start: {jac_err:.2e}")

    out = {"segment": f"{start.name} -> {end.name}", "mission": SEGMENT_MISSION,
           "n_nodes": n, "runs": runs, "expected_time_s": SEGMENT_TF_EXPECTED_S,
           "start_guess_time_s": float(w0[0]), "jacobian_check_max_abs_err": jac_err}
    log(f"[segment] SLSQP warm-up (N={n}, {nlp.size} unknowns)")
    nlp.solve(w0, True)
    out["slsqp"] = _slsqp_runs(nlp, w0, runs, True)
    if slsqp_fd:
        out["slsqp_fd"] = _slsqp_runs(nlp, w0, runs, False)

    out["planner"] = {}
    for method in METHODS:
        args = (model, start, end, limits, n, method, mission.max_interval_s)
        solve_segment(*args)  # warm-up: builds (or reuses) the cached NLP
        solve, wall, res = [], [], None
        for r in range(runs):
            t0 = time.perf_counter()
            res = solve_segment(*args)
            wall.append(time.perf_counter() - t0)
            solve.append(res.solve_time_s)
            log(f"[segment] planner {method} run {r + 1}/{runs}: solve "
                f"{res.solve_time_s:.4f} s, t_f {res.time_s:.4f} s")
        assert res is not None
        out["planner"][method] = {
            "solve_s_median": median(solve), "wall_s_median": median(wall),
            "solve_s_runs": solve, "time_s": res.time_s, "success": res.success,
            "starts": res.starts, "iterations": res.iterations,
            "replay_error_m": res.replay_error_m,
            "speed_ratio": out["slsqp"]["solve_s_median"] / median(solve),
        }
    return out


# ---------------------------------------------------------------------------------------
# 3. Context, targets, output
# ---------------------------------------------------------------------------------------

def context() -> dict:
    return {
        "python": platform.python_version(), "casadi": casadi.__version__,
        "numpy": np.__version__, "scipy": scipy.__version__,
        "cpus": os.cpu_count(), "platform": platform.platform(),
        "note": "figures are medians on a shared, noisy machine",
    }


def targets(missions: list[dict], segment: dict | None) -> list[dict]:
    out = []
    for name, n, limit in (("paper_2d", PAPER_NODES["paper_2d"], TARGET_2D_S),
                           ("paper_3d_v02", PAPER_NODES["paper_3d_v02"], TARGET_3D_S)):
        row = next((r for r in missions if r["mission"] == name and r["method"] == "accurate"
                    and r["n_nodes"] == n), None)
        if row is not None:
            value = row["solve_s_median"]
            out.append({"what": f"{name} accurate N={n} total IPOPT solve (s)", "value": value,
                        "target": f"<= {limit:g}", "met": value <= limit})
    if segment is not None:
        for method, row in segment["planner"].items():
            out.append({"what": f"segment speed-up SLSQP / planner {method}",
                        "value": row["speed_ratio"], "target": f">= {TARGET_SPEEDUP:g}",
                        "met": row["speed_ratio"] >= TARGET_SPEEDUP})
    return out


def _fmt(x: float, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "nan"
    return f"{x:.{digits}f}"


def format_report(result: dict) -> str:
    ctx, lines = result["context"], []
    lines.append(f"mintime planner benchmark: python {ctx['python']}, casadi {ctx['casadi']}, "
                 f"numpy {ctx['numpy']}, scipy {ctx['scipy']}, {ctx['cpus']} CPUs "
                 f"({ctx['platform']})")
    lines.append(f"NOTE: {ctx['note']}; medians of {result['runs']} runs after one untimed "
                 "warm-up each.")
    lines.append("")
    lines.append("1. Whole missions (solve = IPOPT time summed over segments and starts; "
                 "wall = plan_mission;")
    lines.append("   build = warm-up wall - warm-up solve; T = planned time; replay = max "
                 "replay error)")
    head = (f"{'mission':<13} {'method':<8} {'N':>4} {'solve_s':>9} {'wall_s':>9} "
            f"{'build_s':>8} {'T_s':>10} {'starts':>6} {'iters':>6} {'replay_m':>9}  target")
    lines += [head, "-" * len(head)]
    for r in result["missions"]:
        mark = ""
        if r["method"] == "accurate" and r["n_nodes"] == PAPER_NODES.get(r["mission"]):
            limit = TARGET_2D_S if r["mission"] == "paper_2d" else TARGET_3D_S
            mark = f"<= {limit:g} s: {'met' if r['solve_s_median'] <= limit else 'MISSED'}"
        if not r["all_success"]:
            mark += " (some segment not converged)"
        if r["starts_varied"]:
            mark += " (starts varied between runs)"
        lines.append(
            f"{r['mission']:<13} {r['method']:<8} {r['n_nodes']:>4} "
            f"{_fmt(r['solve_s_median']):>9} {_fmt(r['wall_s_median']):>9} "
            f"{_fmt(r['build_s']):>8} {_fmt(r['total_time_s'], 2):>10} {r['starts']:>6} "
            f"{r['iterations']:>6} {r['max_replay_error_m']:>9.1e}  {mark}".rstrip())
    seg = result.get("segment")
    if seg is not None:
        s = seg["slsqp"]
        lines.append("")
        lines.append(f"2. One segment, Table II {seg['segment']}, N = {seg['n_nodes']}: SLSQP on "
                     "the paper's Eq. 20-25 vs the planner")
        lines.append(f"   SLSQP gradients: {s['gradients']} (forward sensitivity of the Euler "
                     "recursion, closed form;")
        lines.append(f"   max |analytic - central FD| = {seg['jacobian_check_max_abs_err']:.1e}); "
                     f"start: shortest Dubins path, t_f {seg['start_guess_time_s']:.2f} s; "
                     "solve = minimize() / IPOPT call only")
        head = (f"{'solver':<28} {'solve_s':>9} {'t_f_s':>9} {'success':>7} {'iters':>6} "
                f"{'SLSQP/this':>10}")
        lines += [head, "-" * len(head)]
        rows = [("SLSQP paper (" + s["gradients"] + ")", s)]
        if "slsqp_fd" in seg:
            rows.append(("SLSQP paper (finite-diff.)", seg["slsqp_fd"]))
        rows += [(f"planner {m} (IPOPT)", r) for m, r in seg["planner"].items()]
        for name, r in rows:
            ratio = s["solve_s_median"] / r["solve_s_median"]
            lines.append(f"{name:<28} {_fmt(r['solve_s_median'], 4):>9} "
                         f"{_fmt(r['time_s'], 3):>9} {str(r['success']):>7} "
                         f"{r['iterations']:>6} {_fmt(ratio, 1):>10}")
        lines.append(f"   SLSQP: {s['message']}; {s['function_evaluations']} evaluations, "
                     f"end error {s['end_error_max']:.1e}, speed-bound violation "
                     f"{s['speed_bound_violation_m_s']:.1e} m/s; expected t_f ~ "
                     f"{seg['expected_time_s']} s")
    lines.append("")
    lines.append("3. Targets (printed, not asserted)")
    for t in result["targets"]:
        lines.append(f"   {t['what']}: {t['value']:.4g} (target {t['target']}): "
                     f"{'met' if t['met'] else 'MISSED'}")
    lines.append(f"(benchmark wall time {result['bench_wall_s']:.0f} s)")
    return "\n".join(lines)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=None,
                   help=f"timed runs per figure (default {RUNS_FULL}, {RUNS_QUICK} with --quick)")
    p.add_argument("--quick", action="store_true",
                   help=f"N in {set(NODES_QUICK)} only (plus the paper's N) and {RUNS_QUICK} runs")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object on stdout (the table goes to stderr)")
    p.add_argument("--slsqp-fd", action="store_true",
                   help="also time SLSQP with SciPy's finite-difference gradients")
    args = p.parse_args(argv)
    if args.runs is None:
        args.runs = RUNS_QUICK if args.quick else RUNS_FULL
    if args.runs < 1:
        p.error("--runs must be >= 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    base = NODES_QUICK if args.quick else NODES_FULL
    missions = []
    for name in MISSIONS:
        for method in METHODS:
            for n in sorted(set(base) | {PAPER_NODES[name]}):
                missions.append(bench_mission(name, method, n, args.runs))
    segment = bench_segment(args.runs, args.slsqp_fd)
    result = {
        "context": context(), "runs": args.runs, "quick": args.quick,
        "missions": missions, "segment": segment,
        "targets": targets(missions, segment),
        "bench_wall_s": time.perf_counter() - t0,
    }
    report = format_report(result)
    if args.json:
        print(report, file=sys.stderr)
        print(json.dumps(result, indent=2, allow_nan=True))
    else:
        print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
