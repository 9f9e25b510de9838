"""The manoeuvres flown before the plan to learn how the vehicle answers it: the drag
identification (``--drag-ff auto``) and the heading settle (``--max-heading-std``).

Both fly the same out-and-back from the start pose: out along the plan's initial
heading and back in ``MANOEUVRE_S``, the displacement a raised cosine
``d(t) = A (1 − cos 2πt/T) / 2`` with ``A = v_peak T / π`` (the setpoints carry its
velocity and acceleration), at the plan's own top speed or ``MANOEUVRE_SPEED_M_S`` if
lower, the drag identification (``bridge.vehicle_response``) watching the telemetry.
After each, the vehicle settles at the start pose again.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from bridge.flight_errors import FlightDegraded
from bridge.fly_config import ResponseConfig
from bridge.vehicle_response import MIN_SPEED_M_S

#: the manoeuvre's duration (vehicle s) and its top speed (m/s, or the plan's, if lower)
MANOEUVRE_S = 4.0
MANOEUVRE_SPEED_M_S = 1.5


class ResponseManoeuvres:
    """The manoeuvres of one flight.

    Args:
        stream: the flight's ``SetpointStream``.
        response: the flight's ``DragCompensation`` (what the identification feeds).
        config: ``FlyConfig.response``.
        plan_speed_m_s: the plan's top speed.
        infeasible: ``LimitCheck.infeasible`` (the plan against the vehicle with a drag).
        back_to_start: settles the vehicle at the start pose (the flight's climb).
        log_response: logs ``/vehicle/response`` with the name of the moment.
        say: the flight's event (text, level).
    """

    def __init__(self, stream, response, config: ResponseConfig, plan_speed_m_s: float,
                 infeasible: Callable, back_to_start: Callable[[], None],
                 log_response: Callable[[str], None], say) -> None:
        self.stream = stream
        self.response = response
        self.config = config
        self.speed_m_s = min(MANOEUVRE_SPEED_M_S, plan_speed_m_s)
        self.infeasible = infeasible
        self.back_to_start = back_to_start
        self.log_response = log_response
        self.say = say

    def identify_drag(self, start) -> None:
        """The identification manoeuvre from ``start`` (the start pose at rest), so that
        the feed-forward is known before the plan starts: switched on in flight, it meets
        an autopilot integrator already carrying the drag, and the two overshoot
        together. Only with ``drag_ff`` "auto" (given, or off: nothing to identify
        first). FlightDegraded when the plan is infeasible with the drag found."""
        resp = self.response
        peak = self.speed_m_s
        if resp.mode != "auto" or peak < 2.0 * MIN_SPEED_M_S:
            return   # given, or turned off (identified from the plan's motion, logged only)
        self.stream.phase = "identifying the vehicle's drag"
        self.out_and_back(start, peak, "identifying the vehicle's drag")
        if not self.take_drag_fit():
            fit = resp.fit
            self.say(f"the vehicle's drag could not be identified ({fit.samples} samples"
                     + (f", {fit.c_per_s:.3f} +- {fit.stderr_per_s:.3f} /s" if
                        fit.c_per_s is not None and fit.stderr_per_s is not None else "")
                     + "): flying without a drag feed-forward", "warning")
            self.log_response("identification manoeuvre")
        self.back_to_start()   # the feed-forward fades in meanwhile (FADE_S)

    def settle_heading(self, start) -> None:
        """Start the plan only on a heading the vehicle itself is sure of
        (``max_heading_std_deg``, from ODOMETRY's yaw variance). A vehicle whose
        estimator learns its heading from horizontal acceleration against GNSS (PX4's)
        can say it is ready to arm long before it knows its heading, and learns no more
        of it on the ground; flown then, every acceleration setpoint is flown rotated by
        the heading's error (``docs/px4.md``). So, in the air, the out-and-back is flown
        until the heading settles, up to ``heading_manoeuvres`` times; a heading that does
        not settle is a FlightDegraded (the flight ends in HOLD before the plan). A
        vehicle that does not report the figure is not held back."""
        link, cfg = self.stream.link, self.config
        limit = math.radians(cfg.max_heading_std_deg)
        std = link.state.heading_std_rad
        if limit <= 0.0 or std is None or std <= limit:
            return
        self.stream.phase = "settling the vehicle's heading"
        t0 = link.clock.now()
        for k in range(cfg.heading_manoeuvres):
            self.out_and_back(start, self.speed_m_s,
                              f"the vehicle's heading is known to +-{math.degrees(std):.1f} "
                              f"deg (the plan waits for +-{cfg.max_heading_std_deg:g})")
            if self.response.mode == "auto":
                self.take_drag_fit()   # not identified yet: more samples, before the plan
            self.back_to_start()
            std = link.state.heading_std_rad
            if std <= limit:
                self.say(f"the vehicle's heading settled: +-{math.degrees(std):.1f} deg "
                         f"after {k + 1} manoeuvre{'s' * (k > 0)} "
                         f"({link.clock.now() - t0:.1f} s)")
                return
        raise FlightDegraded(f"the vehicle's heading is still known to only "
                             f"+-{math.degrees(std):.1f} deg after {cfg.heading_manoeuvres} "
                             f"manoeuvres (the plan waits for +-{cfg.max_heading_std_deg:g}):"
                             f" check its compass, or fly with --max-heading-std 0")

    def out_and_back(self, start, peak_m_s: float, what: str) -> None:
        """From ``start``, out along its heading and back in ``MANOEUVRE_S`` at up to
        ``peak_m_s`` (module docstring), the drag identification watching the telemetry.
        The caller settles at the start pose again."""
        stream = self.stream
        link = stream.link
        amp = peak_m_s * MANOEUVRE_S / math.pi   # d(t) = amp (1 - cos 2pi t/T) / 2
        w = 2.0 * math.pi / MANOEUVRE_S
        u = np.array([math.cos(float(start.yaw_rad)), math.sin(float(start.yaw_rad)), 0.0])
        self.say(f"{what}: {amp:.1f} m out along the plan's first heading and back in "
                 f"{MANOEUVRE_S:g} s, at up to {peak_m_s:.1f} m/s")
        t0 = link.clock.now()

        def pose():
            t = min(link.clock.now() - t0, MANOEUVRE_S)
            d = amp * (1.0 - math.cos(w * t)) / 2.0
            return dataclasses.replace(start, pos_m=start.pos_m + d * u,
                                       vel_m_s=amp * w * math.sin(w * t) / 2.0 * u,
                                       acc_m_s2=amp * w * w * math.cos(w * t) / 2.0 * u)

        link.on_message = lambda msg, _wall: self.response.observe(msg, link.state)
        try:
            stream.hold(pose, lambda: link.clock.now() - t0 >= MANOEUVRE_S,
                        MANOEUVRE_S + 5.0, f"the manoeuvre ({what})")
        finally:
            link.on_message = None

    def take_drag_fit(self) -> bool:
        """Refit the drag on the manoeuvres' samples. Identified just now (once): say it,
        log it, and check the plan against the vehicle's limits with it, so that one it
        cannot fly ends the flight in HOLD before the plan (FlightDegraded); True then."""
        resp = self.response
        if not resp.update(self.stream.link.clock.now()):
            return False
        fit = resp.fit
        self.say(f"the vehicle's drag: {fit.c_per_s:.3f} /s (+- {fit.stderr_per_s:.3f}, "
                 f"{fit.samples} samples): the plan's acceleration setpoints carry "
                 f"{resp.gain_per_s:.3f} m/s2 per m/s")
        self.log_response("identification manoeuvre")
        refusal, _, _ = self.infeasible(resp.gain_per_s)
        if refusal:
            raise FlightDegraded(f"{refusal}: not flying it")
        return True
