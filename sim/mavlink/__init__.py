"""The vehicle on the wire: a PX4-flavoured MAVLink 2 endpoint over UDP loopback.

``server.VehicleServer`` wraps a ``sim.simulation.Simulation`` in PX4 SITL's
conventions (``docs/mavlink.md``): system 1, component 1, the API link on
127.0.0.1:14580+N and the GCS link on 127.0.0.1:18570+N, PX4 custom modes, COMMAND_ACK
semantics, parameters, offboard setpoints. ``mintime sim`` (``sim.cli``) runs it.
"""
