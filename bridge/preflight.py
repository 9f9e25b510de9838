"""Before arming: the vehicle found and ready, the plan where the vehicle is, and the
plan against the vehicle's limits and drag. Each refusal is a FlightError (REFUSED)
before anything is armed.

The limits are what the vehicle reports (PX4's parameter names; a limit it does not
report is not checked, and said); the plan may need at most ``LIMIT_MARGIN`` of the
tilt and of the thrust:

- tilt: ``atan(|a_h + c·v_h| / g)`` against MPC_TILTMAX_AIR, ``a_h`` the plan's
  horizontal acceleration, ``v_h`` its velocity, ``c`` the vehicle's linear drag (1/s)
  the autopilot has to tilt against;
- collective thrust: MPC_THR_HOVER × ``|a + c·v_h − g| / g`` against MPC_THR_MAX;
- speed: the plan's top speed against MPC_XY_VEL_MAX, without a margin.

The drag is the given feed-forward's (``--drag-ff C``) here, and the identified one once
a manoeuvre has measured it (``bridge.response_manoeuvres``).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as m

from bridge.exit_codes import ExitCode
from bridge.flight_errors import FlightError
from bridge.link_errors import LinkError
from bridge.startup_pace import sitl_speed_factor

#: a plan may use at most this share of a vehicle limit (tilt, thrust) it is checked on
LIMIT_MARGIN = 0.8
G = 9.80665


def plan_samples(trajectory):
    """The plan sampled at 10 Hz (one ``TrajectorySample`` of arrays): what its limits and
    its top speed are read from."""
    t = np.linspace(0.0, trajectory.duration_s, max(2, int(trajectory.duration_s * 10)))
    return trajectory.sample(t)


def find_vehicle(link, timeout_wall_s: float, say) -> None:
    """Wait for the vehicle's heartbeat, say what it is, and read its event definitions
    (``bridge.px4_events``). LinkError when no vehicle is heard."""
    link.wait_heartbeat(timeout_wall_s)
    say(f"vehicle found on {link.url}: {link.describe_vehicle()}, mode "
        f"{link.state.mode_name}")
    say(link.load_event_definitions())


def wait_ready(link, timeout_wall_s: float) -> None:
    """The vehicle answers commands, has a local position and its clock, and passes its
    pre-arm checks (SYS_STATUS); LinkError naming what did not come."""
    try:
        link.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_HOME_POSITION)
    except LinkError as exc:
        raise LinkError(f"the vehicle sends heartbeats but answers no command ({exc});"
                        " if it signs its link, check --signing-key") from None
    link.wait_for(lambda: link.state.pos_ned_m is not None and link.clock.valid,
                  timeout_wall_s, "a local position from the vehicle")
    link.wait_for(lambda: link.state.prearm_ok, timeout_wall_s,
                  "the vehicle to be ready to arm (SYS_STATUS pre-arm check)")


def start_offset(start, pos_ned_m, relative: bool, max_offset_m: float,
                 say) -> tuple[float, float]:
    """The (N, E) offset (m) the plan is flown at: where the vehicle is against the
    plan's start with ``relative``, else (0, 0) after checking that the vehicle is within
    ``max_offset_m`` of the start (FlightError, REFUSED)."""
    off = (pos_ned_m[0] - float(start.pos_ned_m[0]), pos_ned_m[1] - float(start.pos_ned_m[1]))
    if relative:
        say(f"plan shifted by ({off[0]:.2f}, {off[1]:.2f}) m to start here")
        return off
    if math.hypot(*off) > max_offset_m:
        raise FlightError(
            f"the plan starts at N {float(start.pos_ned_m[0]):.2f} E "
            f"{float(start.pos_ned_m[1]):.2f} m but the vehicle is at N {pos_ned_m[0]:.2f} E "
            f"{pos_ned_m[1]:.2f} m ({math.hypot(*off):.2f} m away, more than "
            f"{max_offset_m:g} m); move it or fly with --relative", ExitCode.REFUSED)
    return (0.0, 0.0)


class LimitCheck:
    """The plan (``samples``: ``plan_samples``) against the vehicle's limits."""

    def __init__(self, samples) -> None:
        self.samples = samples
        #: MPC_TILTMAX_AIR (rad), MPC_THR_HOVER, MPC_THR_MAX as the vehicle reports them
        #: (None: not reported)
        self.tilt_max_rad: float | None = None
        self.hover_thrust: float | None = None
        self.max_thrust: float | None = None

    def check(self, link, response, monitor, say) -> None:
        """Read the vehicle's limits and check the plan against them (``infeasible``,
        and its top speed against ``MPC_XY_VEL_MAX``); say what was checked. Also gives
        ``response`` (``DragCompensation``) the velocity loop's damping of the
        acceleration feed-forward (``MPC_XY_VEL_D_ACC``), and ``monitor`` the speed-up a
        SITL announces (``sitl_speed_factor``). FlightError (REFUSED)."""
        speed = monitor.plan_speed_m_s
        p = link.read_params(["MPC_TILTMAX_AIR", "MPC_XY_VEL_MAX", "MPC_THR_HOVER",
                              "MPC_THR_MAX", "COM_DL_LOSS_T", "COM_OBC_LOSS_T",
                              "MPC_XY_VEL_D_ACC"])
        response.damping(p["MPC_XY_VEL_D_ACC"])
        if response.on and response.accel_gain != 1.0:
            say(f"the plan's acceleration is streamed {response.accel_gain:.2f}x: the "
                f"vehicle's velocity loop damps it by MPC_XY_VEL_D_ACC "
                f"{p['MPC_XY_VEL_D_ACC']:g}")
        tilt = None if p["MPC_TILTMAX_AIR"] is None else math.radians(p["MPC_TILTMAX_AIR"])
        vmax = p["MPC_XY_VEL_MAX"]
        self.tilt_max_rad, self.hover_thrust, self.max_thrust = \
            tilt, p["MPC_THR_HOVER"], p["MPC_THR_MAX"]
        monitor.announced_speedup = sitl_speed_factor(p["COM_DL_LOSS_T"], p["COM_OBC_LOSS_T"])
        drag = response.fixed_per_s or 0.0
        refusal, tilt_needed, thrust_needed = self.infeasible(drag)
        if refusal:
            raise FlightError(refusal, ExitCode.REFUSED)
        if vmax is not None and speed > vmax:
            raise FlightError(f"the plan flies at up to {speed:.2f} m/s; the vehicle allows "
                              f"{vmax:.2f} m/s (MPC_XY_VEL_MAX)", ExitCode.REFUSED)
        thr_max = self.max_thrust
        unchecked = [name for name, value in (("tilt", tilt), ("thrust", thr_max),
                                              ("speed", vmax)) if value is None]
        say(f"limits ok: the plan needs {math.degrees(tilt_needed):.2f} deg of tilt"
            + (f" (vehicle {math.degrees(tilt):.0f} deg)" if tilt is not None else "")
            + (f", {100 * thrust_needed:.0f} % of full thrust (vehicle "
               f"{100 * thr_max:.0f} %)" if thrust_needed is not None
               and thr_max is not None else "")
            + f", {speed:.2f} m/s" + (f" with a drag of {drag:g} /s" if drag else "")
            + (f"; not reported by the vehicle, not checked: {', '.join(unchecked)}"
               if unchecked else ""),
            "warning" if len(unchecked) == 3 else "info")

    def infeasible(self, drag_per_s: float) -> tuple[str | None, float, float | None]:
        """What the plan asks of the vehicle with a linear drag of ``drag_per_s`` (1/s),
        against the limits read by ``check`` (module docstring): (the refusal or None,
        the tilt needed (rad), the thrust needed (share of full; None without a hover
        thrust))."""
        tilt, hover, thr_max = self.tilt_max_rad, self.hover_thrust, self.max_thrust
        acc = np.array(self.samples.acc_ned_m_s2, float)
        acc[:, :2] += drag_per_s * np.asarray(self.samples.vel_ned_m_s, float)[:, :2]
        tilt_needed = math.atan2(float(np.max(np.hypot(acc[:, 0], acc[:, 1]))), G)
        specific = float(np.max(np.linalg.norm(acc - np.array([0.0, 0.0, G]), axis=1)))
        thrust_needed = None if hover is None else hover * specific / G
        margin, why = LIMIT_MARGIN, f" with its drag of {drag_per_s:.2f} /s" \
            if drag_per_s else ""
        if tilt is not None and tilt_needed > margin * tilt:
            return (f"the plan needs {math.degrees(tilt_needed):.1f} deg of tilt{why}; the "
                    f"vehicle allows {math.degrees(tilt):.1f} deg (flown with "
                    f"{100 * (1 - margin):.0f} % margin)", tilt_needed, thrust_needed)
        if thrust_needed is not None and thr_max is not None and \
                thrust_needed > margin * thr_max:
            return (f"the plan needs {100 * thrust_needed:.0f} % of full thrust{why}; the "
                    f"vehicle allows {100 * thr_max:.0f} % (MPC_THR_MAX, flown with "
                    f"{100 * (1 - margin):.0f} % margin)", tilt_needed, thrust_needed)
        return None, tilt_needed, thrust_needed
