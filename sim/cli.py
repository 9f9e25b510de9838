"""Run the simulated vehicle as a MAVLink server on UDP loopback (like PX4 SITL).

Prints a one-line banner (ports, speedup, seed, sensor profile) on stdout, then a live
status line on stderr. Ctrl-C (or SIGTERM) stops it cleanly.
"""

from __future__ import annotations

import argparse
import signal
import sys


def triple_arg(text: str) -> tuple[float, float, float]:
    parts = [float(x) for x in text.split(",")]
    if len(parts) != 3:
        raise argparse.ArgumentTypeError("expected three comma-separated numbers")
    return parts[0], parts[1], parts[2]


def param_arg(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        if not sep or not name.strip():
            raise ValueError
        return name.strip().upper(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE with a number, got {text!r}")\
            from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--instance", "-i", type=int, default=0,
                        help="PX4 SITL instance N: system id N+1, API link 14580+N -> "
                             "14540+N, GCS link 18570+N -> 14550 (default 0)")
    parser.add_argument("--speedup", type=float, default=1.0,
                        help="simulated seconds per wall second (default 1 = real time)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--profile", default="mocap", help="sensor profile: mocap or gnss")
    parser.add_argument("--airframe", default="iris")
    parser.add_argument("--home", type=triple_arg, metavar="LAT,LON,ALT",
                        help="home latitude, longitude (deg) and altitude AMSL (m); "
                             "default PX4 SITL's 47.397742,8.545594,488")
    parser.add_argument("--wind", type=triple_arg, metavar="N,E,D", help="steady wind (m/s)")
    parser.add_argument("--gusts", type=float, default=0.0, metavar="STD",
                        help="gust standard deviation (m/s)")
    parser.add_argument("--signing-key", metavar="KEY",
                        help="MAVLink 2 signing: 64 hex digits or a passphrase (SHA-256)")
    parser.add_argument("--api-port", type=int, help="bind port of the API link (0 = any)")
    parser.add_argument("--api-remote-port", type=int, help="first destination of the API link")
    parser.add_argument("--gcs-port", type=int, help="bind port of the GCS link (0 = any)")
    parser.add_argument("--gcs-remote-port", type=int, help="first destination of the GCS link")
    parser.add_argument("--no-gcs", action="store_true", help="serve the API link only")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after S simulated seconds")
    parser.add_argument("--param", "-p", action="append", default=[], type=param_arg,
                        metavar="NAME=VALUE",
                        help="set a parameter at start-up, as PARAM_SET would (repeatable; "
                             "e.g. COM_OF_LOSS_T=2.5)")
    parser.add_argument("--quiet", "-q", action="store_true", help="no live status line")


def _status_line(server) -> str:
    sim = server.sim
    st = sim.vehicle.status
    est = sim.ekf.estimate()
    n, e, d = est.pos_ned_m
    drops = server.total_drops()
    return (f"t={sim.t_s:8.1f}s {st.mode.px4_name:<12} {'ARMED' if st.armed else 'disarmed':<8}"
            f" N {n:7.2f} E {e:7.2f} alt {-d:6.2f} m  load {100 * server.load:3.0f}%"
            f"  drops {drops}" + (f"  lag {server.lag_s:.1f}s" if server.lag_s else ""))


def run(args: argparse.Namespace, observer=None) -> int:
    """Serve the vehicle until stopped. ``observer``: ``VehicleServer.observer``, called
    after every tick (what watches the vehicle from this process)."""
    from planner.geodetic import Home
    from sim.mavlink.server import ServerConfig, VehicleServer
    from sim.mavlink.signing import parse_signing_key
    from sim.simulation import SimConfig, Simulation

    try:
        try:
            key = parse_signing_key(args.signing_key) if args.signing_key else None
        except ValueError as exc:
            raise ValueError(f"--signing-key: {exc}") from None
        sim = Simulation(SimConfig(airframe=args.airframe, sensor_profile=args.profile,
                                   seed=args.seed, wind_ned_m_s=args.wind or (0.0, 0.0, 0.0),
                                   gust_std_m_s=args.gusts))
        config = ServerConfig(instance=args.instance, speedup=args.speedup,
                              home=Home(*args.home) if args.home else Home(), signing_key=key,
                              api_port=args.api_port, api_remote_port=args.api_remote_port,
                              gcs_port=args.gcs_port, gcs_remote_port=args.gcs_remote_port,
                              gcs=not args.no_gcs)
        server = VehicleServer(sim, config)
        for name, value in args.param:
            refused = server.params.set(name, value)
            if refused:
                server.close()
                raise ValueError(f"--param {name}={value:g}: {refused}")
    except (ValueError, OSError) as exc:
        print(f"mintime sim: error: {exc}", file=sys.stderr)
        return 2

    server.observer = observer
    stop = {"flag": False}

    def _terminate(_signum, _frame) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGTERM, _terminate)
    links = ", ".join(f"{lk.name.upper()} 127.0.0.1:{lk.port} -> {lk.remote[1]}"
                      for lk in server.links)
    print(f"mintime sim: instance {args.instance} (system {server.system_id}), {links}, "
          f"speedup {args.speedup:g}x, "
          f"seed {args.seed}, profile {args.profile}, airframe {args.airframe}, "
          f"signing {'on' if key else 'off'}"
          + "".join(f", {name}={value:g}" for name, value in args.param), flush=True)
    tty = sys.stderr.isatty()

    def status(srv) -> None:
        if args.quiet:
            return
        line = _status_line(srv)
        sys.stderr.write(("\r" + line) if tty else (line + "\n"))
        sys.stderr.flush()

    try:
        server.run(should_stop=lambda: stop["flag"], duration_s=args.duration,
                   on_status=status, status_every_s=1.0 if tty else 5.0)
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    if tty and not args.quiet:
        sys.stderr.write("\n")
    print(f"mintime sim: stopped at t={sim.t_s:.1f} s; dropped input: "
          f"{ {k: v for k, v in server.drop_summary().items() if v} or 'none'}", flush=True)
    return 0
