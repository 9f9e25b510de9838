"""The vehicle's geofence: geometry, and breaches acted on in every mode."""

from __future__ import annotations

import math

import pytest

from sim.geofence import (
    area_violation,
    margin_m,
    point_in_circle,
    point_in_polygon,
    violation,
)
from sim.mission_items import FenceAreas, FenceCircle, FencePolygon, MissionState, NavItem, NavKind
from sim.modes import FlightMode
from sim.setpoint import Setpoint
from sim.simulation import SimConfig, Simulation

SQUARE = ((-10.0, -10.0), (10.0, -10.0), (10.0, 10.0), (-10.0, 10.0))
# An L: the square's north-east quarter cut away (concave at (0, 0)).
ELL = ((-10.0, -10.0), (10.0, -10.0), (10.0, 0.0), (0.0, 0.0), (0.0, 10.0), (-10.0, 10.0))


def test_point_in_polygon_even_odd():
    assert point_in_polygon(0.0, 0.0, SQUARE)
    assert point_in_polygon(9.99, -9.99, SQUARE)
    assert not point_in_polygon(10.01, 0.0, SQUARE)
    assert not point_in_polygon(0.0, -30.0, SQUARE)
    assert point_in_polygon(5.0, -5.0, ELL) and point_in_polygon(-5.0, 5.0, ELL)
    assert not point_in_polygon(5.0, 5.0, ELL)            # the notch
    assert not point_in_polygon(0.0, 0.0, ((0.0, 0.0), (1.0, 1.0)))   # not a polygon
    # Vertex order does not matter.
    assert point_in_polygon(5.0, -5.0, tuple(reversed(ELL)))


def test_point_in_circle_and_margins():
    assert point_in_circle(3.0, 4.0, (0.0, 0.0), 5.0)
    assert not point_in_circle(3.0, 4.01, (0.0, 0.0), 5.0)
    fence = FenceAreas(polygons=(FencePolygon(SQUARE, True),),
                       circles=(FenceCircle((5.0, 5.0), 2.0, False),))
    assert margin_m(fence, 0.0, 0.0) == pytest.approx(math.hypot(5, 5) - 2.0)
    assert margin_m(fence, -9.0, 0.0) == pytest.approx(1.0)      # 1 m inside the square
    assert margin_m(fence, -12.0, 0.0) == pytest.approx(-2.0)    # 2 m outside it
    assert margin_m(fence, 5.0, 5.5) == pytest.approx(-1.5)      # inside the exclusion
    assert margin_m(FenceAreas(), 1e6, 1e6) == math.inf
    assert margin_m(FenceAreas(), 3.0, 4.0, (0.0, 0.0), 10.0) == pytest.approx(5.0)


def test_inclusion_areas_are_a_union_and_exclusions_win():
    """PX4: inside ANY inclusion area, outside EVERY exclusion area."""
    two = FenceAreas(polygons=(FencePolygon(SQUARE, True),),
                     circles=(FenceCircle((30.0, 0.0), 5.0, True),
                              FenceCircle((0.0, 0.0), 1.0, False)))
    assert area_violation(two, 5.0, 5.0) is None
    assert area_violation(two, 30.0, 3.0) is None                 # in the second area only
    assert area_violation(two, 20.0, 0.0) == "outside every inclusion area"
    assert area_violation(two, 0.5, 0.0) == "inside exclusion circle 2"
    one = FenceAreas(polygons=(FencePolygon(SQUARE, True),))
    assert area_violation(one, 11.0, 0.0) == "outside inclusion polygon 1"
    assert violation(one, (0.0, 0.0, -3.0), (0.0, 0.0, 0.0), 0.0, 2.0) == \
        "max vertical distance 3.0 m > 2 m"
    assert violation(FenceAreas(), (6.0, 8.0, -1.0), (0.0, 0.0, 0.0), 8.0, 0.0) == \
        "max horizontal distance 10.0 m > 8 m"
    assert violation(FenceAreas(), (6.0, 8.0, -1.0), None, 8.0, 0.0) is None


def _airborne(seed: int, altitude_m: float = 2.5) -> Simulation:
    sim = Simulation(SimConfig(seed=seed))
    assert sim.run_until(lambda s: s.estimate().healthy, 30.0)
    assert sim.vehicle.arm().accepted and sim.vehicle.takeoff(altitude_m).accepted
    assert sim.run_until(lambda s: s.vehicle.status.mode is FlightMode.HOLD, 20.0)
    return sim


def _offboard_to(sim: Simulation, target, seconds: float, stop=None) -> None:
    """Stream a position setpoint at 50 Hz for ``seconds`` (OFFBOARD), as a companion."""
    sp = Setpoint(pos_ned_m=target, yaw_rad=0.0)
    v = sim.vehicle
    v.set_offboard_setpoint(sp, sim.t_s)
    if v.status.mode is not FlightMode.OFFBOARD:
        assert v.set_mode(FlightMode.OFFBOARD).accepted
    for _ in range(round(seconds * 50)):
        v.set_offboard_setpoint(sp, sim.t_s)
        sim.run_for(0.02)
        if stop is not None and stop(sim):
            return


def _fence_events(sim: Simulation) -> list[str]:
    return [e.text for e in sim.vehicle.events if e.text.startswith("geofence")]


@pytest.mark.parametrize("action, mode", [(2, FlightMode.HOLD), (3, FlightMode.RTL),
                                          (5, FlightMode.LAND), (4, FlightMode.LAND)])
def test_max_horizontal_distance_breach_in_offboard_acts_once(action, mode):
    """GF_MAX_HOR_DIST 4 m, an OFFBOARD setpoint 10 m away: the breach switches the
    vehicle to the GF_ACTION mode once, with a critical event naming the limit."""
    sim = _airborne(seed=10 + action)
    v, p = sim.vehicle, sim.vehicle.params
    p.GF_ACTION, p.GF_MAX_HOR_DIST = action, 4.0
    p.RTL_RETURN_ALT, p.RTL_DESCEND_ALT = 3.0, 2.0
    _offboard_to(sim, (10.0, 0.0, -2.5), 15.0,
                 stop=lambda s: s.vehicle.status.mode is not FlightMode.OFFBOARD)
    assert v.status.mode is mode and v.status.failsafe
    sim.run_for(1.0)
    events = _fence_events(sim)
    assert len(events) == 1 and events[0].startswith("geofence: max horizontal distance 4.")
    assert events[0].endswith("m > 4 m")
    breach = next(e for e in v.events if e.text.startswith("geofence"))
    assert breach.severity == "critical"
    n = sim.truth().pos_ned_m[0]
    if mode is FlightMode.RTL:
        assert n < 4.0          # on its way home
    else:
        assert 3.5 < n < 5.0    # stopped near the limit, not at the setpoint 10 m out
    if action == 4:
        assert any("terminate not simulated" in e.text for e in v.events)


def test_warning_only_and_once_per_breach():
    """GF_ACTION 1 (warning): the mode stays; one event per breach, a new breach only
    after coming back inside."""
    sim = _airborne(seed=20)
    v, p = sim.vehicle, sim.vehicle.params
    p.GF_ACTION, p.GF_MAX_VER_DIST = 1, 4.0
    _offboard_to(sim, (0.0, 0.0, -5.5), 4.0)
    assert v.status.mode is FlightMode.OFFBOARD and len(_fence_events(sim)) == 1
    assert _fence_events(sim)[0].startswith("geofence: max vertical distance")
    _offboard_to(sim, (0.0, 0.0, -2.5), 4.0)
    _offboard_to(sim, (0.0, 0.0, -5.5), 4.0)
    assert len(_fence_events(sim)) == 2 and v.status.mode is FlightMode.OFFBOARD


def _mission(sim: Simulation, *waypoints) -> None:
    items = (NavItem(0, NavKind.TAKEOFF, (0.0, 0.0, -3.0)),
             *(NavItem(k, NavKind.WAYPOINT, wp) for k, wp in enumerate(waypoints, 1)))
    sim.vehicle.load_mission(items, mission_id=1)


def test_inclusion_polygon_breach_in_mission_holds():
    sim = Simulation(SimConfig(seed=21))
    assert sim.run_until(lambda s: s.estimate().healthy, 30.0)
    v = sim.vehicle
    v.load_fence(FenceAreas(polygons=(FencePolygon(SQUARE, True),)), fence_id=1)
    _mission(sim, (20.0, 0.0, -3.0))
    assert v.arm().accepted and v.set_mode(FlightMode.MISSION).accepted
    assert sim.run_until(lambda s: s.vehicle.status.mode is FlightMode.HOLD, 20.0)
    assert _fence_events(sim) == ["geofence: outside inclusion polygon 1"]
    assert v.mission_state is MissionState.PAUSED and v.reached == [0]
    sim.run_for(6.0)
    n = sim.truth().pos_ned_m[0]
    assert 9.5 < n < 11.5   # held at the boundary it crossed


def test_no_false_breach_inside_the_fence():
    """A square mission inside an inclusion polygon, around an exclusion circle, with
    both distance limits on: no breach from takeoff to the end."""
    sim = Simulation(SimConfig(seed=22))
    assert sim.run_until(lambda s: s.estimate().healthy, 30.0)
    v, p = sim.vehicle, sim.vehicle.params
    p.GF_MAX_HOR_DIST, p.GF_MAX_VER_DIST = 12.0, 5.0
    v.load_fence(FenceAreas(polygons=(FencePolygon(SQUARE, True),),
                            circles=(FenceCircle((3.0, 3.0), 1.5, False),)), fence_id=1)
    _mission(sim, (7.0, 0.0, -3.0), (7.0, 7.0, -3.0), (0.0, 7.0, -3.0), (0.0, 0.0, -3.0))
    assert v.arm().accepted and v.set_mode(FlightMode.MISSION).accepted
    assert sim.run_until(lambda s: s.vehicle.mission_state is MissionState.COMPLETE, 30.0)
    assert _fence_events(sim) == [] and v.status.mode is FlightMode.MISSION
    assert v.reached == [0, 1, 2, 3, 4]


def test_arming_is_refused_outside_the_fence():
    sim = Simulation(SimConfig(seed=23))
    assert sim.run_until(lambda s: s.estimate().healthy, 30.0)
    v = sim.vehicle
    away = ((20.0, 20.0), (30.0, 20.0), (30.0, 30.0), (20.0, 30.0))
    v.load_fence(FenceAreas(polygons=(FencePolygon(away, True),)), fence_id=1)
    res = v.arm()
    assert not res.accepted and "geofence: outside inclusion polygon 1" in res.reason
    v.params.GF_ACTION = 0   # no action: PX4 does not check
    assert v.arm().accepted
