"""Direct transcriptions of the minimum-time segment problem (Eq. 18-25) for IPOPT.

Two schemes share the model ``f`` of ``planner.model`` and one interface:

``paper`` (:class:`EulerSingleShooting`)
    Exactly the paper's: unknowns ξ = [t_f, U_1 .. U_N] (Eq. 21), states computed
    recursively with explicit Euler X_{k+1} = X_k + h f(X_k, U_k) (Eq. 22),
    h = t_f / (N − 1) (Eq. 20), X_N = X_f (Eq. 23d), control bounds (Eq. 24) on ξ
    and path bounds (Eq. 25) on every node.

``accurate`` (:class:`MultipleShooting`)
    Multiple shooting: node states are unknowns too, and continuity
    X_{k+1} = Φ_h(X_k, U_k) is imposed with ``substeps`` RK4 steps per interval, so the
    piecewise-constant controls, replayed through the continuous dynamics, reach X_f.

In both the control is held constant over each of the N − 1 intervals, so θ and V are
affine in time between nodes: bounds that hold at the nodes hold everywhere.
The interval length is capped, h ≤ ``max_interval_s``, as a bound on t_f.

A transcription is built once per (scheme, model, N) and cached; boundary conditions
and limits are solve-time arguments, so solving another segment costs no rebuild.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from planner.limits import Limits
from planner.model import PointMassModel

IPOPT_OPTIONS = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    "ipopt.tol": 1e-8,
    "ipopt.mu_strategy": "adaptive",
    "ipopt.acceptable_tol": 1e-7,
    "ipopt.max_iter": 3000,
}

MIN_SEGMENT_TIME_S = 1e-3


@dataclass(frozen=True)
class Guess:
    """An initial guess: t_f (s), node states [N, nx] and interval controls [N-1, nu]."""

    tf: float
    states: np.ndarray
    controls: np.ndarray


@dataclass(frozen=True)
class RawSolution:
    """What IPOPT returned for one segment, before any replay or checking.

    ``states`` are the transcription's own node states (Euler's recursion for ``paper``).
    """

    tf: float
    states: np.ndarray
    controls: np.ndarray
    status: str
    success: bool
    iterations: int
    solve_time_s: float


def _ipopt_stats(solver: ca.Function) -> tuple[str, bool, int]:
    stats = solver.stats()
    return (str(stats.get("return_status", "unknown")), bool(stats.get("success", False)),
            int(stats.get("iter_count", -1)))


class EulerSingleShooting:
    """The paper's scheme: Eq. 21 unknowns, Eq. 22 Euler recursion, single shooting."""

    method = "paper"

    def __init__(self, model: PointMassModel, n_nodes: int) -> None:
        if n_nodes < 3:
            raise ValueError(f"need at least 3 nodes per segment, got {n_nodes}")
        self.model, self.n_nodes = model, n_nodes
        nx, nu, n = model.nx, model.nu, n_nodes
        tf = ca.SX.sym("tf")
        u = ca.SX.sym("U", nu, n)  # U_1 .. U_N (Eq. 21); U_N does not enter Eq. 22
        x0 = ca.SX.sym("X0", nx)
        h = tf / (n - 1)
        xk = x0
        path = []
        for k in range(n - 1):
            xk = xk + h * model.f(xk, u[:, k])
            path.append(xk)
        # Path bounds (Eq. 25) on nodes 2..N-1 (only the bounded components), final state.
        bounded = [model.i_speed] + ([model.i_theta] if model.dim == 3 else [])
        g = [p[bounded] for p in path[:-1]] + [path[-1]]
        self._bounded = bounded
        self._w = ca.vertcat(tf, ca.vec(u))
        self._states_fn = ca.Function("states", [self._w, x0], [ca.horzcat(x0, *path).T])
        nlp = {"x": self._w, "p": x0, "f": tf, "g": ca.vertcat(*g)}
        self._solver = ca.nlpsol("euler_ss", "ipopt", nlp, IPOPT_OPTIONS)

    def solve(self, x0: np.ndarray, xf: np.ndarray, limits: Limits, max_interval_s: float,
              guess: Guess) -> RawSolution:
        m, n = self.model, self.n_nodes
        ulb, uub = m.control_bounds(limits)
        slb, sub = m.state_bounds(limits)
        lbx = np.concatenate([[MIN_SEGMENT_TIME_S], np.tile(ulb, n)])
        ubx = np.concatenate([[max_interval_s * (n - 1)], np.tile(uub, n)])
        lbg = np.concatenate([np.tile(slb[self._bounded], n - 2), xf])
        ubg = np.concatenate([np.tile(sub[self._bounded], n - 2), xf])
        u0 = np.vstack([guess.controls, guess.controls[-1:]])
        w0 = np.concatenate([[guess.tf], u0.reshape(-1)])
        w0 = np.clip(w0, lbx, ubx)
        t0 = time.perf_counter()
        sol = self._solver(x0=w0, p=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        elapsed = time.perf_counter() - t0
        status, success, iters = _ipopt_stats(self._solver)
        w = np.asarray(sol["x"]).ravel()
        controls = w[1:].reshape(n, m.nu)[:-1]
        states = np.asarray(self._states_fn(w, x0))
        return RawSolution(float(w[0]), states, controls, status, success, iters, elapsed)


class MultipleShooting:
    """Multiple shooting over one or more consecutive segments (the default scheme).

    Unknowns: every node state, the control of every interval and one t_f per segment;
    continuity X_{k+1} = Φ_h(X_k, U_k) with the segment's own h = t_f / (N − 1). Segment
    s ends on the node where segment s + 1 starts. With one segment this is the
    ``accurate`` transcription; with several it is the joint mission problem, whose
    interior configurations may be fixed in full or in position only.

    Args:
        model: the point-mass model. n_nodes: N per segment. n_segments: S.
        scheme: "rk4" (``substeps`` RK4 steps per interval) or "euler" (Eq. 22).
        options: IPOPT options over ``IPOPT_OPTIONS`` (a replan's looser tolerance).
    """

    def __init__(self, model: PointMassModel, n_nodes: int, n_segments: int = 1,
                 scheme: str = "rk4", substeps: int = 2, options: dict | None = None) -> None:
        if n_nodes < 3:
            raise ValueError(f"need at least 3 nodes per segment, got {n_nodes}")
        self.model, self.n_nodes, self.n_segments = model, n_nodes, n_segments
        self.method = "accurate" if scheme == "rk4" else "paper"
        nx, nu, n = model.nx, model.nu, n_nodes
        step = rk4_interval(model, substeps) if scheme == "rk4" else euler_interval(model)
        k_total = n_segments * (n - 1)  # intervals
        xs = [ca.SX.sym(f"X{k}", nx) for k in range(k_total + 1)]
        us = [ca.SX.sym(f"U{k}", nu) for k in range(k_total)]
        tfs = [ca.SX.sym(f"tf{s}") for s in range(n_segments)]
        g = [xs[k + 1] - step(xs[k], us[k], tfs[k // (n - 1)] / (n - 1))
             for k in range(k_total)]
        # Interleave [X1 U1 X2 U2 ... X_end tf...] so the KKT matrix stays banded.
        parts = []
        for k in range(k_total):
            parts += [xs[k], us[k]]
        parts += [xs[-1], *tfs]
        self._w = ca.vertcat(*parts)
        nlp = {"x": self._w, "f": ca.sum1(ca.vertcat(*tfs)), "g": ca.vertcat(*g)}
        self._solver = ca.nlpsol(f"ms_{scheme}", "ipopt", nlp,
                                 {**IPOPT_OPTIONS, **(options or {})})

    @property
    def n_intervals(self) -> int:
        return self.n_segments * (self.n_nodes - 1)

    def pack(self, states: np.ndarray, controls: np.ndarray, tfs) -> np.ndarray:
        """Decision vector from node states [K+1, nx], controls [K, nu], t_f per segment."""
        parts = []
        for k in range(self.n_intervals):
            parts += [states[k], controls[k]]
        parts += [states[self.n_intervals], np.atleast_1d(np.asarray(tfs, dtype=float))]
        return np.concatenate(parts)

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        nx, nu, k = self.model.nx, self.model.nu, self.n_intervals
        body = w[: k * (nx + nu)].reshape(k, nx + nu)
        states = np.vstack([body[:, :nx], w[k * (nx + nu): k * (nx + nu) + nx]])
        return states, body[:, nx:], w[k * (nx + nu) + nx:]

    def bounds(self, configs: list[np.ndarray], limits, max_interval_s: float,
               free_interior: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
        """lbx/ubx: path bounds (Eq. 25) on every node, configurations fixed.

        Args:
            configs: S + 1 configuration states. The first and last are fixed in full.
            limits: one ``Limits`` for every segment, or a sequence of S (a segment's
                bounds apply to its nodes; a node two segments share takes the tighter).
            free_interior: state indices left free (within the path bounds) at the
                interior configurations; positions are always fixed.
        """
        m, n, s_count = self.model, self.n_nodes, self.n_segments
        per_segment = list(limits) if isinstance(limits, (list, tuple)) \
            else [limits] * s_count
        lb = np.empty((self.n_intervals + 1, m.nx))
        ub = np.empty_like(lb)
        ulb_all = np.empty((self.n_intervals, m.nu))
        uub_all = np.empty_like(ulb_all)
        for s, lim in enumerate(per_segment):
            slb, sub = m.state_bounds(lim)
            ulb, uub = m.control_bounds(lim)
            a, b = s * (n - 1), (s + 1) * (n - 1)
            if s == 0:
                lb[a], ub[a] = slb, sub
            else:  # the shared node: the tighter of the two segments' bounds
                lb[a], ub[a] = np.maximum(lb[a], slb), np.minimum(ub[a], sub)
            lb[a + 1:b + 1], ub[a + 1:b + 1] = slb, sub
            ulb_all[a:b], uub_all[a:b] = ulb, uub
        free_lb, free_ub = lb.copy(), ub.copy()
        for s, cfg in enumerate(configs):
            k = s * (n - 1)
            lb[k], ub[k] = cfg, cfg
            if 0 < s < s_count:
                for i in free_interior:
                    lb[k, i], ub[k, i] = free_lb[k, i], free_ub[k, i]
        lbx = self.pack(lb, ulb_all, np.full(s_count, MIN_SEGMENT_TIME_S))
        ubx = self.pack(ub, uub_all,
                        np.full(s_count, max_interval_s * (n - 1)))
        return lbx, ubx

    def solve_joint(self, configs: list[np.ndarray], limits, max_interval_s: float,
                    states: np.ndarray, controls: np.ndarray, tfs,
                    free_interior: tuple[int, ...] = ()):
        """Solve from an initial guess; returns (states, controls, tfs, status, ok, it, s)."""
        lbx, ubx = self.bounds(configs, limits, max_interval_s, free_interior)
        w0 = np.clip(self.pack(states, controls, tfs), lbx, ubx)
        t0 = time.perf_counter()
        sol = self._solver(x0=w0, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
        elapsed = time.perf_counter() - t0
        status, success, iters = _ipopt_stats(self._solver)
        xs, us, tf = self.unpack(np.asarray(sol["x"]).ravel())
        return xs, us, tf, status, success, iters, elapsed

    def solve(self, x0: np.ndarray, xf: np.ndarray, limits: Limits, max_interval_s: float,
              guess: Guess) -> RawSolution:
        """One segment from x0 to xf (requires ``n_segments == 1``)."""
        if self.n_segments != 1:
            raise ValueError("solve() is for one segment; use solve_joint()")
        xs, us, tf, status, ok, iters, elapsed = self.solve_joint(
            [x0, xf], limits, max_interval_s, guess.states, guess.controls, [guess.tf])
        return RawSolution(float(tf[0]), xs, us, status, ok, iters, elapsed)


def euler_interval(model: PointMassModel) -> ca.Function:
    """Φ_h(X, U) = X + h f(X, U): one explicit Euler step (Eq. 22)."""
    x = ca.SX.sym("X", model.nx)
    u = ca.SX.sym("U", model.nu)
    h = ca.SX.sym("h")
    return ca.Function("euler_interval", [x, u, h], [x + h * model.f(x, u)])


def rk4_interval(model: PointMassModel, substeps: int) -> ca.Function:
    """Φ_h(X, U): ``substeps`` classical RK4 steps over an interval of length h."""
    x = ca.SX.sym("X", model.nx)
    u = ca.SX.sym("U", model.nu)
    h = ca.SX.sym("h")
    dt = h / substeps
    xk = x
    for _ in range(substeps):
        k1 = model.f(xk, u)
        k2 = model.f(xk + dt / 2 * k1, u)
        k3 = model.f(xk + dt / 2 * k2, u)
        k4 = model.f(xk + dt * k3, u)
        xk = xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("rk4_interval", [x, u, h], [xk])


METHODS = ("accurate", "paper")


@lru_cache(maxsize=32)
def transcription(method: str, dim: int, n_nodes: int):
    """The cached single-segment transcription for a scheme, dimension and node count."""
    model = PointMassModel(dim)
    if method == "paper":
        return EulerSingleShooting(model, n_nodes)
    if method == "accurate":
        return MultipleShooting(model, n_nodes)
    raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")


@lru_cache(maxsize=8)
def joint_transcription(method: str, dim: int, n_nodes: int, n_segments: int) -> MultipleShooting:
    """The cached joint (whole-mission) transcription; ``paper`` uses Euler steps (Eq. 22)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    scheme = "rk4" if method == "accurate" else "euler"
    return MultipleShooting(PointMassModel(dim), n_nodes, n_segments, scheme)
