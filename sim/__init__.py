"""The simulated quadrotor: Eq. 2 rigid body, motors, sensors, EKF, the paper's autopilot.

Runs headless in-process (tests, batch runs) and, through ``sim.mavlink``, as a
MAVLink vehicle on UDP. Everything inside is NED (z down), SI units, radians.
"""
