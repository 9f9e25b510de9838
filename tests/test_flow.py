"""The exact flow of piecewise-constant controls against an independent integrator."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from planner.flow import propagate, rates, replay


def _f(_t, x, u):
    _, _, _, th, ps, v = x
    return [v * np.cos(ps) * np.cos(th), v * np.sin(ps) * np.cos(th), v * np.sin(th),
            u[0], u[1], u[2]]


@pytest.mark.parametrize("rate_scale", [0.0, 1e-9, 1e-3, 0.1, 1.0])
def test_propagate_matches_dop853(rate_scale):
    rng = np.random.default_rng(7)
    for _ in range(40):
        x0 = rng.normal(size=6)
        x0[5] = abs(x0[5])
        u = rng.normal(size=3) * rate_scale
        u[2] = rng.normal() * 0.05
        tau = rng.uniform(0.0, 5.0)
        ref = solve_ivp(_f, (0, tau), x0, args=(u,), rtol=1e-12, atol=1e-13,
                        method="DOP853").y[:, -1]
        np.testing.assert_allclose(propagate(x0, u, tau), ref, atol=1e-9)


def test_rates_is_the_derivative_of_the_flow():
    x0 = np.array([1.0, -2.0, 3.0, 0.1, 0.7, 0.15])
    u = np.array([0.02, -0.1, 0.005])
    vel, acc = rates(x0, u)
    eps = 1e-5
    fwd, back = propagate(x0, u, eps), propagate(x0, u, -eps)
    np.testing.assert_allclose(vel, (fwd[:3] - back[:3]) / (2 * eps), atol=1e-9)
    v_fwd, _ = rates(fwd, u)
    v_back, _ = rates(back, u)
    np.testing.assert_allclose(acc, (v_fwd - v_back) / (2 * eps), atol=1e-8)


def test_replay_chains_intervals():
    x0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.1])
    controls = np.array([[0.0, 0.1, 0.01], [0.01, -0.1, 0.0], [0.0, 0.0, -0.01]])
    nodes = replay(x0, controls, 2.0)
    assert nodes.shape == (4, 6)
    for k in range(3):
        np.testing.assert_allclose(nodes[k + 1], propagate(nodes[k], controls[k], 2.0))
