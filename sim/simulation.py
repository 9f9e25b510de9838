"""The one loop that wires the vehicle together, at its rates (RotorPy-style).

Per physics tick (default 500 Hz, fixed step, RK4 — ``sim.dynamics``):

    wind → rigid body step → truth → sensors (their own rates) → EKF
         → every control tick (default 250 Hz): vehicle modes → autopilot → mixer

The autopilot flies with its airframe's tuning (``sim.autopilot.tuning``) unless given
gains; its integrators are held at zero while the vehicle is landed.

The clock is the simulation's own: ``t_s = tick / physics_rate_hz``, an integer count,
so a run is the same bit for bit for the same seed whatever the wall clock does. The
autopilot flies on the EKF's estimate; the truth is kept beside it for logging and
analysis only. Every random draw (sensor noise, wind gusts) comes from one generator
seeded by the caller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.airframe import Airframe, airframe
from sim.autopilot import Autopilot, AutopilotGains, AutopilotOutput
from sim.dynamics import RigidBody
from sim.estimator import Ekf, EkfTuning, Estimate
from sim.motors import mix
from sim.nav_state import NavState
from sim.sensors import SensorSuite, profile
from sim.setpoint import Setpoint
from sim.vehicle import Vehicle
from sim.vehicle_params import VehicleParams


@dataclass(frozen=True)
class SimConfig:
    """How a simulation is built. Rates in Hz; ``seed`` feeds the one generator."""

    airframe: str = "iris"
    sensor_profile: str = "mocap"
    seed: int = 0
    physics_rate_hz: int = 500
    control_rate_hz: int = 250
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: float = 0.0
    gust_time_constant_s: float = 2.0

    def __post_init__(self) -> None:
        if self.physics_rate_hz <= 0 or self.control_rate_hz <= 0 \
                or self.physics_rate_hz % self.control_rate_hz:
            raise ValueError("physics_rate_hz must be a positive multiple of control_rate_hz")


class Simulation:
    """A vehicle in a world: step it, command it, read its truth and its estimate."""

    def __init__(self, config: SimConfig | None = None,
                 params: VehicleParams | None = None,
                 gains: AutopilotGains | None = None) -> None:
        self.config = cfg = config or SimConfig()
        self.rng = np.random.default_rng(cfg.seed)
        self.airframe: Airframe = airframe(cfg.airframe)
        self.body = RigidBody(self.airframe)
        self.body.wind.steady_n, self.body.wind.steady_e, self.body.wind.steady_d = \
            cfg.wind_ned_m_s
        self.sensors = SensorSuite(profile(cfg.sensor_profile), self.rng)
        self.ekf = Ekf(EkfTuning.from_profile(self.sensors.profile))
        self.autopilot = Autopilot(self.airframe, gains, 1.0 / cfg.control_rate_hz)
        self.vehicle = Vehicle(params)
        self.tick = 0
        self.dt = 1.0 / cfg.physics_rate_hz
        self._control_every = cfg.physics_rate_hz // cfg.control_rate_hz
        self.motor_cmd = (0.0, 0.0, 0.0, 0.0)
        self.last_output: AutopilotOutput | None = None
        self.active_setpoint: Setpoint | None = None
        self._gust_draws = np.empty(0)
        self._gust_i = 0
        #: the latest measurement of each kind ("ImuSample", "PositionFix", ...).
        self.latest: dict[str, object] = {}
        self._sensors_due_s = -math.inf

    @property
    def t_s(self) -> float:
        return self.tick * self.dt

    @property
    def time_us(self) -> int:
        """Simulation time in integer microseconds (MAVLink time_usec)."""
        return self.tick * 1_000_000 // self.config.physics_rate_hz

    def truth(self):
        return self.body.truth(self.t_s)

    def estimate(self) -> Estimate:
        return self.ekf.estimate()

    # -- the loop -----------------------------------------------------------------------

    def step(self) -> None:
        """Advance one physics tick."""
        # The hot loop: t_s is computed here rather than through the property, and the
        # truth is built only on the ticks where a sensor can be due.
        if self.config.gust_std_m_s > 0.0:
            self._gust_step()
        self.body.step(self.motor_cmd, self.dt)
        self.tick = tick = self.tick + 1
        t_s = tick * self.dt
        if t_s >= self._sensors_due_s:
            sensors, process, latest = self.sensors, self.ekf.process, self.latest
            for meas in sensors.step(self.body.truth(t_s)):
                process(meas)
                latest[type(meas).__name__] = meas
            self._sensors_due_s = sensors.next_due_s()
        if tick % self._control_every == 0:
            self._control(t_s)

    def run_for(self, seconds: float) -> None:
        """Advance ``seconds`` of simulation time (rounded to whole ticks)."""
        for _ in range(round(seconds * self.config.physics_rate_hz)):
            self.step()

    def run_until(self, predicate, timeout_s: float) -> bool:
        """Step until ``predicate(sim)`` is true or ``timeout_s`` simulated seconds pass."""
        end = self.tick + round(timeout_s * self.config.physics_rate_hz)
        while self.tick < end:
            if predicate(self):
                return True
            self.step()
        return bool(predicate(self))

    def _control(self, t_s: float) -> None:
        # The estimate's values the vehicle and the autopilot fly on (the EKF's, never the
        # truth), read without building an Estimate at every tick.
        pos, vel, psi, theta, phi, psi_dot, theta_dot, phi_dot, healthy = \
            self.ekf.control_inputs()
        af = self.airframe
        last = self.last_output
        thrust_frac = last.thrust_n / af.weight_n if last is not None else 0.0
        vehicle = self.vehicle
        sp = vehicle.update(NavState(t_s, pos, vel, psi, healthy, thrust_frac))
        self.active_setpoint = sp
        status = vehicle.status
        if status.landed:   # the integrators start from zero at each take-off (as PX4's)
            self.autopilot.reset_integrators()
        if not status.armed:
            self.motor_cmd = (0.0, 0.0, 0.0, 0.0)
            self.last_output = None
            return
        if sp is None:  # armed on the ground: idle
            idle = af.idle_thrust_fraction * af.weight_n / 4.0
            self.motor_cmd = (idle, idle, idle, idle)
            self.last_output = None
            return
        out = self.autopilot.update_values(sp, pos, vel, psi, theta, phi, psi_dot, theta_dot,
                                           phi_dot)
        self.last_output = out
        self.motor_cmd = mix(af, out.thrust_n, out.tau_psi_nm, out.tau_theta_nm,
                             out.tau_phi_nm)

    def _gust_step(self) -> None:
        """First-order Gauss-Markov gusts, σ = gust_std_m_s, τ = gust_time_constant_s."""
        cfg = self.config
        if self._gust_i + 3 > self._gust_draws.size:
            self._gust_draws = self.rng.standard_normal(3 * cfg.physics_rate_hz)
            self._gust_i = 0
        a = math.exp(-self.dt / cfg.gust_time_constant_s)
        b = cfg.gust_std_m_s * math.sqrt(1.0 - a * a)
        w, g, i = self.body.wind, self._gust_draws, self._gust_i
        w.gust_n = a * w.gust_n + b * g[i]
        w.gust_e = a * w.gust_e + b * g[i + 1]
        w.gust_d = a * w.gust_d + b * g[i + 2]
        self._gust_i += 3

    # -- helpers for users --------------------------------------------------------------

    @property
    def latest_imu(self):
        return self.latest.get("ImuSample")

    @property
    def latest_mag(self):
        return self.latest.get("MagSample")

    @property
    def latest_baro(self):
        return self.latest.get("BaroSample")

    @property
    def latest_position_fix(self):
        return self.latest.get("PositionFix")
