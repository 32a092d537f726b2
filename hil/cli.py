"""`hil` command line: parses arguments, calls the library, prints.

Exit codes (README.md): 0 success, 1 a run that ended in a safety stop or failed metric,
2 bad input. Bad input prints one line, no traceback, unless ``--debug`` is given.
"""

from __future__ import annotations

import os

# One BLAS thread unless the user says otherwise: the loop's algebra is on 3- to 12-vectors, where a pool
# only hands calls over and spins (hil/engine/blas.py). Set before numpy (and scipy, OpenCV) load their
# OpenBLAS, which read it once; the campaign's Dask workers inherit it.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from hil.errors import BadInputError, SafetyStop

Handler = Callable[[argparse.Namespace], int]


def _print_result(result: dict[str, Any], as_json: bool, summary: str) -> None:
    """Readable summary first; with --json the result is the last stdout line."""
    if not as_json:
        print(summary)
    else:
        print(json.dumps(result, separators=(",", ":")))


def _cmd_bench(args: argparse.Namespace) -> int:
    from hil import bench

    names = bench.available()
    if args.name is None:
        print("benchmarks: " + ", ".join(names))
        return 0
    try:
        run = bench.load(args.name)
    except KeyError:
        raise BadInputError(f"unknown benchmark {args.name!r}; available: {', '.join(names)}") from None
    result = run(quick=args.quick)
    summary = "\n".join(f"{k}: {v}" for k, v in result.items())
    _print_result(result, args.json, summary)
    return 0


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from hil.scenario.loader import format_scenarios

    print(format_scenarios())
    return 0


def _cmd_optimize(args: argparse.Namespace) -> int:
    from hil.planning.optimize import optimize_base, plot_search

    result = optimize_base(task=args.task, dims=args.dims, radius=args.radius, seed=args.seed)
    summary = result.summary()
    if args.plot:
        plot_search(result, args.plot)
        summary += f"\n  search-space plot: {args.plot}"
    _print_result(result.to_dict(), args.json, summary)
    return 0


def _cmd_log_info(args: argparse.Namespace) -> int:
    from hil.log.info import format_log_info
    from hil.log.reader import log_info

    if args.json:
        _print_result(log_info(args.log), True, "")
    else:
        print(format_log_info(args.log))
    return 0


def _cmd_fmu_build(args: argparse.Namespace) -> int:
    from fmus.build import available, build

    if args.name is not None and args.name not in available():
        raise BadInputError(f"unknown FMU {args.name!r}; available: {', '.join(available())}")
    for path in build(args.name, args.out):
        print(path)
    return 0


def _cmd_fmu_check(args: argparse.Namespace) -> int:
    from fmus.build import check

    report = check(args.path)
    print(report)
    return 0 if report.ok else 1


def _cmd_rig_check(args: argparse.Namespace) -> int:
    from rig.check import check_rig, load_rig_config

    rows = check_rig(load_rig_config(args.config))
    width = max(len(r.device) for r in rows)
    cwidth = max(len(r.check) for r in rows)
    for r in rows:
        print(f"{'PASS' if r.ok else 'FAIL'}  {r.device:<{width}}  {r.check:<{cwidth}}  {r.value}")
    failed = sum(not r.ok for r in rows)
    print(f"{len(rows) - failed} passed, {failed} failed")
    return 0 if failed == 0 else 1


def _cmd_run(args: argparse.Namespace) -> int:
    from hil.system.cli_support import run_command

    code, result, summary = run_command(
        args.scenario,
        vehicle=args.vehicle,
        duration=args.duration,
        realtime=args.realtime,
        live=args.live,
        log=args.log,
        seed=args.seed,
    )
    _print_result(result, args.json, summary)
    return code


def _cmd_replay(args: argparse.Namespace) -> int:
    from hil.system.cli_support import replay_command

    code, result, summary = replay_command(
        args.log, topic=args.topic, scenario=args.scenario, out_log=args.out, duration=args.duration
    )
    _print_result(result, args.json, summary)
    return code


def _cmd_campaign(args: argparse.Namespace) -> int:
    from hil.campaign.command import campaign_command

    return campaign_command(
        Path(args.campaign), workers=args.workers, scheduler=args.scheduler, out=args.out, as_json=args.json
    )


def _cmd_experiment(args: argparse.Namespace) -> int:
    from hil.experiments import experiment_command

    code, _, text = experiment_command(args.name, args.out, args.json)
    print(text)
    return code


def _cmd_mavsim(args: argparse.Namespace) -> int:
    from hil.mavsim import run_from_args

    return run_from_args(args)


def build_parser() -> argparse.ArgumentParser:
    """The `hil` argument parser: one subcommand per entry of the README's table, each with its handler."""
    parser = argparse.ArgumentParser(
        prog="hil",
        description="vms-hil: hardware-in-the-loop co-simulation of vehicle-manipulator systems.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("bench", help="run a benchmark and print its figures")
    p.add_argument("name", nargs="?", help="benchmark name (omit to list them)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line, last")
    p.add_argument("--quick", action="store_true", help="short run (smoke test, not for publication)")
    p.set_defaults(handler=_cmd_bench)

    p = sub.add_parser("run", help="run a scenario (built-in name or TOML path) on the rig")
    p.add_argument("scenario", metavar="SCENARIO_OR_PATH")
    p.add_argument(
        "--vehicle", metavar="KIND|fmu:PATH|replay:LOG", help="auv, ground, aerial, fmu:X, replay:X"
    )
    p.add_argument("--duration", type=float, metavar="S", help="simulated seconds (default: the scenario's)")
    p.add_argument("--realtime", action="store_true", help="pace the run by the wall clock")
    p.add_argument("--live", action="store_true", help="serve the run over Foxglove WebSocket (127.0.0.1)")
    p.add_argument("--log", metavar="PATH", help="MCAP log path (default: the scenario's log.path)")
    p.add_argument("--seed", type=int, metavar="N")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line, last")
    p.set_defaults(handler=_cmd_run)

    p = sub.add_parser("replay", help="run a scenario with the vehicle's motion replayed from a log")
    p.add_argument("log", metavar="LOG", help="an MCAP log of hil run, or a ROS 2 bag in MCAP")
    p.add_argument("--topic", default="/vehicle/pose", help="pose topic to replay (default /vehicle/pose)")
    p.add_argument("--scenario", metavar="S", help="scenario to run (default: the one recorded in the log)")
    p.add_argument("--duration", type=float, metavar="S", help="simulated seconds (default: the log's)")
    p.add_argument("--out", metavar="PATH", help="MCAP log of the replayed run")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line, last")
    p.set_defaults(handler=_cmd_replay)

    p = sub.add_parser("scenarios", help="list the built-in scenarios")
    p.set_defaults(handler=_cmd_scenarios)

    p = sub.add_parser("optimize", help="optimal vehicle placement for a task (constrained PSO)")
    p.add_argument("--task", choices=("valve", "pendulum"), default="valve")
    p.add_argument("--dims", type=int, choices=(2, 3), default=3, help="2: x, y (ground); 3: x, y, z")
    p.add_argument("--radius", type=float, default=0.15, help="safety sphere radius, m (eq. 11)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--plot", metavar="PATH", help="write a PNG of the search space")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line, last")
    p.set_defaults(handler=_cmd_optimize)

    p = sub.add_parser("log", help="inspect MCAP logs")
    log_sub = p.add_subparsers(dest="log_command", metavar="LOG_COMMAND", required=True)
    q = log_sub.add_parser("info", help="channels, message counts, time range of a log")
    q.add_argument("log", help="an MCAP file")
    q.add_argument("--json", action="store_true")
    q.set_defaults(handler=_cmd_log_info)

    p = sub.add_parser("fmu", help="build and check FMUs")
    fmu_sub = p.add_subparsers(dest="fmu_command", metavar="FMU_COMMAND", required=True)
    q = fmu_sub.add_parser("build", help="build the project's FMUs from source (gcc)")
    q.add_argument("name", nargs="?", help="one FMU (default: all)")
    q.add_argument("--out", type=Path, default=None, help="output directory (default: the user cache)")
    q.set_defaults(handler=_cmd_fmu_build)
    q = fmu_sub.add_parser("check", help="validate any FMU and list its variables")
    q.add_argument("path", help="an .fmu file")
    q.set_defaults(handler=_cmd_fmu_check)

    p = sub.add_parser("rig", help="rig bring-up")
    rig_sub = p.add_subparsers(dest="rig_command", metavar="RIG_COMMAND", required=True)
    q = rig_sub.add_parser("check", help="connect and sanity-check every device (default: the simulated rig)")
    q.add_argument("--config", metavar="RIG.toml", help="hardware addresses per device")
    q.set_defaults(handler=_cmd_rig_check)

    p = sub.add_parser("experiment", help="the paper's experiments: logs, figures and a report")
    p.add_argument("name", choices=("exp1", "exp2", "exp3", "all"))
    p.add_argument("--out", type=Path, metavar="DIR", help="default experiments/<name>")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line, last")
    p.set_defaults(handler=_cmd_experiment)

    p = sub.add_parser("campaign", help="many runs (grid / samples over scenario keys) on Dask")
    p.add_argument("campaign", metavar="CAMPAIGN", help="a campaign TOML file or a shipped example's name")
    p.add_argument("--workers", type=int, metavar="N", help="local Dask workers (default: the cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="an existing Dask cluster")
    p.add_argument("--out", type=Path, metavar="DIR", help="default runs/campaigns/<name>")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line, last")
    p.set_defaults(handler=_cmd_campaign)

    from hil.mavsim import build_parser as mavsim_parser

    p = sub.add_parser("mavsim", help="MAVLink multirotor emulator (own process, 127.0.0.1)")
    mavsim_parser(p)
    p.set_defaults(handler=_cmd_mavsim)

    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """The `hil` command: parse ``argv`` (default: the process's), run the subcommand, return its exit code
    (0; 1 on a safety stop or a failed check; 2 on bad input, with one `hil: error:` line; 130 on Ctrl-C)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 0
    try:
        return handler(args)
    except BadInputError as exc:
        if args.debug:
            traceback.print_exc()
        print(f"hil: error: {exc}", file=sys.stderr)
        return 2
    except SafetyStop as exc:
        if args.debug:
            traceback.print_exc()
        print(f"hil: safety stop: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("hil: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
