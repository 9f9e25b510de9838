"""The simulated vehicle hovering in HOLD after take-off: the state the simulator
benchmarks start from (``bench_sim``, ``bench_sim_micro``, ``bench_sim_udp``)."""

from __future__ import annotations

from sim.modes import FlightMode
from sim.simulation import SimConfig, Simulation

#: take-off altitude (m above home) of every simulator benchmark
TAKEOFF_ALT_M = 2.5


def airborne(profile: str = "mocap", seed: int = 0) -> Simulation:
    """A simulation with a converged EKF, armed, taken off to ``TAKEOFF_ALT_M``, in HOLD.

    Raises RuntimeError if the EKF does not converge within 30 simulated seconds.
    """
    sim = Simulation(SimConfig(sensor_profile=profile, seed=seed))
    if not sim.run_until(lambda s: s.estimate().healthy, 30.0):
        raise RuntimeError("EKF did not converge")
    sim.vehicle.arm()
    sim.vehicle.takeoff(TAKEOFF_ALT_M)
    sim.run_until(lambda s: s.vehicle.status.mode is FlightMode.HOLD, 20.0)
    return sim
