"""Plan a minimum-time trajectory for a mission file (Eq. 18-25, segment by segment).

Prints a table per segment (time, solve time, iterations, status, replay error, worst
bound violation) and the totals; ``--json`` prints one JSON object instead. Progress
goes to stderr. Exit status: 0 planned, 1 a segment did not converge, 2 bad input
(unreadable or malformed mission, or one that cannot be flown within its limits).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", help="mission TOML file, or a shipped mission name "
                                        "(paper_2d, paper_3d_v02, paper_3d)")
    parser.add_argument("--method", choices=("accurate", "paper"), default="accurate",
                        help="accurate: RK4 multiple shooting (default); paper: the paper's "
                             "explicit Euler single shooting (Eq. 22)")
    parser.add_argument("--joint", action=argparse.BooleanOptionalAction, default=None,
                        help="also solve the whole mission jointly, interior headings and "
                             "speeds free (positions still fixed); default: on for a "
                             "ground-station waypoint file (.plan, QGC WPL), off otherwise")
    parser.add_argument("--limits", metavar="MISSION",
                        help="plan with the [limits] of this mission TOML (or shipped "
                             "name) instead of the mission's own (a waypoint file's "
                             "default: fast_2d's small-quadrotor limits)")
    parser.add_argument("--nodes", type=int, metavar="N",
                        help="nodes per segment (overrides the mission file)")
    parser.add_argument("--no-multistart", action="store_true",
                        help="one start per segment (faster, may land in a local minimum)")
    parser.add_argument("--out", type=Path, metavar="FILE",
                        help="write the trajectory as JSON (mintime fly can fly it)")
    parser.add_argument("--plots", type=Path, metavar="DIR",
                        help="write PNG figures (path, time profiles) into DIR")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object on stdout instead of the table")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")


def _table(summary: dict, dim: int) -> str:
    lines = [
        f"mission {summary['mission']} ({dim}d, N = {summary['nodes_per_segment']}, "
        f"method {summary['method']}{', joint' if summary['joint'] else ''})",
        f"{'segment':<14}{'time [s]':>10}{'solve [ms]':>12}{'iter':>6}{'starts':>7}  "
        f"{'status':<28}{'replay [m]':>11}{'bound viol.':>12}",
    ]
    for s in summary["segments"]:
        lines.append(
            f"{s['start'] + ' -> ' + s['end']:<14}{s['time_s']:>10.4f}"
            f"{s['solve_time_s'] * 1e3:>12.1f}{s['iterations']:>6d}{s['starts']:>7d}  "
            f"{s['status']:<28}{s['replay_error_m']:>11.1e}{s['max_bound_violation']:>12.1e}")
    lines.append(f"{'total':<14}{summary['total_time_s']:>10.4f}"
                 f"{summary['solve_time_s'] * 1e3:>12.1f}   "
                 f"(wall {summary['wall_time_s']:.2f} s with NLP construction; chord lower "
                 f"bound {summary['lower_bound_s']:.3f} s)")
    if summary["joint"]:
        lines.append(f"joint: {summary['total_time_s']:.4f} s against "
                     f"{summary['sequential_time_s']:.4f} s segment by segment "
                     f"({summary['joint_saving_s']:.3f} s faster, "
                     f"{100 * summary['joint_saving_s'] / summary['sequential_time_s']:.2f} %)")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from planner import PlannerError, load_mission, plan_mission

    def progress(msg: str) -> None:
        if not args.quiet:
            print(f"[plan] {msg}", file=sys.stderr, flush=True)

    try:
        limits = load_mission(args.limits).limits if args.limits else None
        mission = load_mission(args.mission, limits)
        if mission.notes:
            progress("items not used: " + "; ".join(mission.notes))
        if args.nodes is not None:
            if not 3 <= args.nodes <= 5000:
                raise PlannerError(f"--nodes must be in 3..5000, got {args.nodes}")
            mission = mission.with_nodes(args.nodes)
        plan = plan_mission(mission, args.method, joint=args.joint,
                            multistart=not args.no_multistart, progress=progress)
    except PlannerError as exc:
        print(f"mintime plan: error: {exc}", file=sys.stderr)
        return 2

    summary = plan.summary()
    if args.out:
        plan.trajectory.save(args.out)
        progress(f"trajectory written to {args.out}")
        summary["trajectory_file"] = str(args.out)
    if args.plots:
        from planner.plots import write_plan_plots

        files = write_plan_plots(plan, args.plots)
        progress(f"{len(files)} plots written to {args.plots}")
        summary["plots"] = [str(f) for f in files]
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(_table(summary, mission.dim))
    failed = [f"{s.start} -> {s.end} ({s.status})" for s in plan.segments if not s.success]
    if failed:
        print(f"mintime plan: warning: IPOPT did not converge on {', '.join(failed)}",
              file=sys.stderr)
        return 1
    return 0
