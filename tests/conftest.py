"""Shared fixtures: plans are solved once per test session (each takes ~0.1-5 s)."""

from __future__ import annotations

import pytest

from planner import load_mission, plan_mission


@pytest.fixture(scope="session")
def mission_2d():
    return load_mission("paper_2d")


@pytest.fixture(scope="session")
def mission_3d():
    return load_mission("paper_3d_v02")


@pytest.fixture(scope="session")
def plan_2d_accurate(mission_2d):
    return plan_mission(mission_2d, "accurate")


@pytest.fixture(scope="session")
def plan_2d_paper(mission_2d):
    return plan_mission(mission_2d, "paper")


@pytest.fixture(scope="session")
def plan_3d_accurate(mission_3d):
    return plan_mission(mission_3d, "accurate")
