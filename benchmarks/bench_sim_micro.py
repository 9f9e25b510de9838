"""The CPU costs behind the simulator's small design choices, measured in this run.

Run through ``python benchmarks/bench_sim.py --micro`` (or this file). The code's comments give
the reason for each choice and point here for the figures, which depend on the machine
and the Python version: one JSON line per choice, ``code`` the place that makes it, ``us``
the microseconds per call (best of the repeats, ``timeit``) of the choice and of its
alternative. Figures on a shared, noisy machine.
"""

from __future__ import annotations

import dataclasses
import json
import socket
import statistics
import subprocess
import sys
import time
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from benchmarks.hover import airborne  # noqa: E402

REPEATS = 7


def _case(name: str, code: str, namespace: dict, number: int = 20_000, **stmts: str) -> dict:
    """The best time of each statement over the repeats, in µs per execution. The
    statements' repeats alternate, so that a machine that changes speed meanwhile slows
    them alike."""
    timers = {k: timeit.Timer(v, globals=namespace) for k, v in stmts.items()}
    best = dict.fromkeys(stmts, float("inf"))
    for _ in range(REPEATS):
        for k, timer in timers.items():
            best[k] = min(best[k], timer.timeit(number))
    return {"case": "micro", "name": name, "code": code,
            "us": {k: round(v / number * 1e6, 3) for k, v in best.items()}}


def records() -> list[dict]:
    """``@record``'s one-update ``__init__`` against a frozen dataclass's generated one."""
    from sim.estimator import Estimate
    from sim.sensors import ImuSample

    sim = airborne()
    est = sim.estimate()
    imu = sim.latest_imu
    out = []
    for cls, value, code in ((Estimate, est, "sim/estimator/output.py"),
                             (ImuSample, imu, "sim/sensors.py")):
        frozen = dataclasses.make_dataclass(
            cls.__name__, [(f.name, object) for f in dataclasses.fields(cls)], frozen=True)
        ns = {"cls": cls, "frozen": frozen,
              "args": tuple(getattr(value, f.name) for f in dataclasses.fields(cls))}
        out.append(_case(f"{cls.__name__} construction", f"sim/records.py ({code})", ns,
                         record="cls(*args)", frozen_dataclass="frozen(*args)"))
    ns = {"ImuSample": ImuSample, "i": imu}
    out.append(_case("ImuSample positional or by keyword", "sim/sensors.py (_imu_sample)", ns,
                     positional="ImuSample(i.t_s, i.accel_body_m_s2, i.gyro_body_rad_s, i.dt_s)",
                     keywords="ImuSample(t_s=i.t_s, accel_body_m_s2=i.accel_body_m_s2,"
                              " gyro_body_rad_s=i.gyro_body_rad_s, dt_s=i.dt_s)"))
    return out


def interpreter() -> list[dict]:
    """Python-level choices of the hot loops: enum constants, comparisons, helper calls."""
    from sim.modes import FlightMode

    ns = {"FlightMode": FlightMode, "_OFFBOARD": FlightMode.OFFBOARD,
          "mode": FlightMode.HOLD, "s": 0.3,
          "v": 1.2, "w": 0.4, "a0": 0.1, "ah": 0.2, "a1": 0.3, "h": 0.002, "kd": 0.1,
          "c": (0.9, 0.002, 0.001, 0.0005, 0.0001, 0.00002, 0.00001)}
    exec("def axis(v, w, a0, ah, a1, c, h, kd):\n"  # one axis of RigidBody.step, as a helper
         "    u = v - w\n"
         "    v1 = v + (c[0] * u + c[1] * a0 + c[2] * ah + c[3] * a1)\n"
         "    return v1, h * v + (c[4] * u + c[5] * a0 + c[6] * ah), a1 - kd * (v1 - w)\n", ns)
    inline = ("u = v - w\n"
              "v1 = v + (c[0] * u + c[1] * a0 + c[2] * ah + c[3] * a1)\n"
              "p1, an = h * v + (c[4] * u + c[5] * a0 + c[6] * ah), a1 - kd * (v1 - w)")
    return [
        _case("enum member test", "sim/vehicle.py (_OFFBOARD, ...)", ns, 200_000,
              module_constant="mode is _OFFBOARD", enum_attribute="mode is FlightMode.OFFBOARD"),
        _case("clamp to [-1, 1]", "sim/attitude.py, sim/motors.py, sim/autopilot.py", ns,
              200_000, comparisons="x = s if s < 1.0 else 1.0\nx = x if x > -1.0 else -1.0",
              min_max="x = min(max(s, -1.0), 1.0)"),
        _case("one RK4 axis", "sim/dynamics.py (RigidBody.step)", ns, 200_000,
              written_out=inline, helper_call="v1, p1, an = axis(v, w, a0, ah, a1, c, h, kd)"),
    ]


def estimator() -> list[dict]:
    """The EKF's: Estimate against control_inputs, the gate's written-out branches."""
    from sim.estimator import correction
    from sim.estimator.output import InnovationRecord

    sim = airborne()
    ekf = sim.ekf
    batch, S = _usual_batch(sim)
    ns = {"ekf": ekf, "sim": sim, "t": sim.t_s, "correction": correction, "batch": batch,
          "S": S, "Record": InnovationRecord, "np": np}
    exec("def general(batch, S):\n"  # the gate with innovation_test for every shape
         "    s, out, i0 = S.tolist(), [], 0\n"
         "    for o in batch:\n"
         "        i1 = i0 + len(o.y)\n"
         "        sd, r, nis = correction.innovation_test(o.y, o.gates,"
         " [row[i0:i1] for row in s[i0:i1]])\n"
         "        out.append(Record(o.t_s, tuple(o.y), sd, r, nis, max(r) <= 1.0))\n"
         "        i0 = i1\n"
         "    return out\n", ns)
    fix = batch[0]
    ns.update(y3=fix.y, s3=S[0:3, 0:3].tolist(), y3v=np.array(fix.y), s3v=S[0:3, 0:3].copy())
    return [
        _case("what the control tick reads", "sim/estimator/ekf.py (Ekf.control_inputs)", ns,
              5000, control_inputs="ekf.control_inputs()", build_estimate="ekf._make_estimate()",
              control_tick="sim._control(t)"),
        _case(f"gate of a batch of {len(batch)} (motion-capture fixes and mag)",
              "sim/estimator/correction.py (gate)", ns, 2000,
              written_out="correction.gate(batch, S)", innovation_test="general(batch, S)"),
        _case("NIS of a 3-component fix", "sim/estimator/correction.py (nis)", ns,
              closed_form="correction.nis(y3, s3)",
              np_linalg_solve="float(y3v @ np.linalg.solve(s3v, y3v))"),
    ]


def _usual_batch(sim):
    """The observations of the next filter update of a hovering motion-capture vehicle and
    their innovation covariance, as ``Ekf._fuse`` gets them."""
    ekf, captured = sim.ekf, []
    fuse = ekf._fuse
    ekf._fuse = lambda batch, H: captured.append((batch, H.copy(), ekf.kf.P.copy())) or fuse(
        batch, H)
    while not captured:
        sim.step()
    del ekf._fuse
    batch, H, P = captured[0]
    return batch, H @ P @ H.T + np.diag([v for o in batch for v in o.r_diag])


def mavlink() -> list[dict]:
    """frame_v2 against pymavlink's pack, and what a sendto and a short sleep cost."""
    from pymavlink.dialects.v20 import common as m

    from sim.mavlink import link

    out = []
    if link.mcrf4xx is not None:
        mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
        msg = m.MAVLink_attitude_message(123456, 0.01, -0.02, 1.5, 0.001, 0.002, -0.003)
        ns = {"link": link, "mav": mav, "msg": msg}
        out.append(_case("frame one ATTITUDE message", "sim/mavlink/link.py (frame_v2)", ns,
                         5000, frame_v2="link.frame_v2(msg, 7, 1, 1)",
                         pymavlink_pack="msg.pack(mav)"))
    out.append({"case": "micro", "name": "sendto of one datagram (median)",
                "code": "sim/mavlink/server.py (OUTPUT_HOLD_WALL_S)", "us": _sendto_us()})
    n = 500
    cpu0 = time.process_time()
    for _ in range(n):
        time.sleep(0.0005)
    out.append({"case": "micro", "name": "CPU of one short sleep and wake-up",
                "code": "sim/mavlink/server.py (MIN_SLEEP_WALL_S)",
                "us": {"process_cpu": round((time.process_time() - cpu0) / n * 1e6, 1)}})
    return out


# A client blocked in select, as MAVSDK and pymavlink are: it prints its port, then reads.
_READER = """import select, socket
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
while True:
    select.select([s], [], [])
    if s.recv(64) == b"q":
        break
"""


def _sendto_us(n: int = 300) -> dict:
    """Median µs of a sendto to a reader blocked in select, and to a socket nobody reads."""
    reader = subprocess.Popen([sys.executable, "-c", _READER], stdout=subprocess.PIPE,
                              text=True)
    idle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    idle.bind(("127.0.0.1", 0))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        waiting = ("127.0.0.1", int(reader.stdout.readline()))
        times: dict[str, list[float]] = {"reader_in_select": [], "nobody_waiting": []}
        for _ in range(n):
            for key, addr in (("reader_in_select", waiting),
                              ("nobody_waiting", idle.getsockname())):
                end = time.perf_counter() + 0.0005  # the reader is back in select, and
                while time.perf_counter() < end:  # this process stays warm (no sleep)
                    pass
                t0 = time.perf_counter()
                sock.sendto(b"x" * 64, addr)
                times[key].append(time.perf_counter() - t0)
        sock.sendto(b"q", waiting)
        reader.wait(timeout=5)
    finally:
        if reader.poll() is None:
            reader.kill()
        sock.close()
        idle.close()
    return {k: round(statistics.median(v) * 1e6, 1) for k, v in times.items()}


def micro_cases() -> list[dict]:
    return records() + interpreter() + estimator() + mavlink()


if __name__ == "__main__":
    for line in micro_cases():
        print(json.dumps(line), flush=True)
