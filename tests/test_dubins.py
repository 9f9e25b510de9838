"""Dubins candidates: every one lands on the goal pose with the right unwrapped heading."""

import math

import numpy as np

from planner.dubins import dubins_candidates


def test_every_candidate_lands_on_the_goal():
    rng = np.random.default_rng(3)
    for _ in range(300):
        start = (*rng.uniform(-10, 10, 2), rng.uniform(-20, 20))
        goal = (*rng.uniform(-10, 10, 2), rng.uniform(-20, 20))
        paths = dubins_candidates(start, goal, rng.uniform(0.3, 3.0))
        assert len(paths) >= 2
        assert [p.length_m for p in paths] == sorted(p.length_m for p in paths)
        for p in paths:
            end = p.end
            assert math.hypot(end[0] - goal[0], end[1] - goal[1]) < 1e-6
            assert abs(end[2] - goal[2]) < 1e-9


def test_straight_ahead_is_the_chord():
    paths = dubins_candidates((0.0, 0.0, 0.0), (10.0, 0.0, 0.0), 1.0)
    assert abs(paths[0].length_m - 10.0) < 1e-9


def test_unwrapped_heading_adds_full_circles():
    one_turn = dubins_candidates((0.0, 0.0, 0.0), (10.0, 0.0, 2 * math.pi), 1.0)[0]
    assert abs(one_turn.length_m - (10.0 + 2 * math.pi)) < 1e-9
    assert abs(one_turn.net_turn_rad - 2 * math.pi) < 1e-12
