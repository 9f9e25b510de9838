"""The setpoint streamed at an instant of the plan: the reference there, its acceleration
with the drag feed-forward and the companion's outer tracking loop added.

    a_sp = g·a_ref + k·v_ref (horizontal)          ``DragCompensation``
         + K_p (p_ref(t_e) − p̂) + K_v (v_ref(t_e) − v̂)   ``TrackingLoop``

``p̂, v̂`` the vehicle's estimate (LOCAL_POSITION_NED) and ``t_e`` its stamp: the plan
is compared with the estimate at the estimate's own time, so that the link's delay does
not read as an error (``bridge.tracking_loop``, ``bridge.vehicle_response``).
"""

from __future__ import annotations

import dataclasses

import numpy as np


def compensated(sample, t_vehicle: float, response):
    """``sample`` with the drag feed-forward (``response``: ``DragCompensation``) on its
    acceleration at vehicle time ``t_vehicle``."""
    acc = response.acceleration(t_vehicle, sample.acc_m_s2, sample.vel_m_s)
    if acc is None:
        return sample
    return dataclasses.replace(sample, acc_m_s2=np.array(acc))


def tracked(sample, now: float, t0: float, reference, tracking, state, offset_ne):
    """``sample`` (sent at vehicle time ``now``) with the outer tracking loop's correction
    (``tracking``: ``TrackingLoop``) on its acceleration: ``reference`` (the plan from
    vehicle time ``t0``) at the estimate's stamp against the estimate (``state``: the
    link's ``VehicleState``; plan + ``offset_ne`` = vehicle local NED)."""
    st = state
    if not tracking.on or st.pos_ned_m is None or st.pos_stamp_s is None:
        return sample
    ref = reference.sample_at(min(max(st.pos_stamp_s, t0), reference.end_s))
    pos, vel = ref.pos_ned_m, ref.vel_m_s
    dn, de = tracking.correction(
        (float(pos[0]) + offset_ne[0], float(pos[1]) + offset_ne[1]),
        (float(vel[0]), float(vel[1])), st.pos_ned_m, st.vel_ned_m_s, now - st.pos_stamp_s)
    if dn == 0.0 and de == 0.0:
        return sample
    acc = np.array(sample.acc_m_s2, float)
    acc[0] += dn
    acc[1] += de
    return dataclasses.replace(sample, acc_m_s2=acc)


def plan_setpoint(reference, now: float, t0: float, response, tracking, state, offset_ne):
    """The setpoint at vehicle time ``now`` of ``reference`` (flown from ``t0``): the
    reference there, ``compensated``, then ``tracked``."""
    sample = compensated(reference.sample_at(now), now, response)
    return tracked(sample, now, t0, reference, tracking, state, offset_ne)
