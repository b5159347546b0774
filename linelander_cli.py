"""``linelander`` command line: one entry point, one subcommand per program.

Subcommands import their program lazily, so the flight code (``companion``) never pulls in
the simulator or the study.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from exc
    if not v > 0.0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def _non_negative_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from exc
    if not v >= 0.0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return v


def _hover(args: argparse.Namespace) -> int:
    from sim_bridge.hover import run_hover

    summary = run_hover(wind_kmh=args.wind_kmh, sigma_kmh=args.sigma_kmh,
                        from_deg=args.from_deg, duration_s=args.seconds, seed=args.seed)
    print(summary.render())
    return 0 if summary.ok else 1


def _sim(args: argparse.Namespace) -> int:
    from sim_bridge.cli import run, settings_from_args
    from sim_bridge.log import configure
    from sim_bridge.server import ConfigError

    configure(json_output=args.log_json, level=args.log_level)
    try:
        settings = settings_from_args(args)
    except ConfigError as exc:
        print(f"linelander sim: {exc}", file=sys.stderr)
        return 2
    return run(settings)


def _add_sim(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from sim_bridge.cli import add_arguments

    sim = sub.add_parser(
        "sim", help="a fake ArduPilot Copter over MAVLink (TCP 5760 like SITL) next to a "
                    "power line, with a simulated LiDAR on MQTT")
    add_arguments(sim)
    sim.set_defaults(func=_sim)


def _companion(args: argparse.Namespace) -> int:
    from companion.app import run_from_args

    return run_from_args(args)


def _replay(args: argparse.Namespace) -> int:
    from pathlib import Path

    from companion.errors import RecordError
    from companion.replay import plot_record

    try:
        out = plot_record(Path(args.record), Path(args.output) if args.output else None)
    except RecordError as exc:
        print(f"linelander replay: {exc}", file=sys.stderr)
        return 2
    print(out)
    return 0


def _add_companion(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    # The options are declared here, not imported, so that building the parser imports
    # nothing of the flight code.
    comp = sub.add_parser(
        "companion", help="the flight-side service: MAVLink + MQTT in, gated GUIDED "
                          "velocity setpoints out (python -m companion)")
    comp.add_argument("--config", default=None, metavar="FILE",
                      help="YAML or TOML settings file (default: $LINELANDER_CONFIG); "
                           "LINELANDER_<SECTION>__<KEY> variables override it")
    comp.add_argument("--check-config", action="store_true",
                      help="validate the settings, gating table and success map, print the "
                           "effective settings as JSON and exit")
    comp.set_defaults(func=_companion)
    rep = sub.add_parser("replay", help="plot a flight record (y-h path, errors and "
                                        "setpoints over time) to a PNG")
    rep.add_argument("record", metavar="RECORD",
                     help="a record folder (or its decisions.jsonl)")
    rep.add_argument("-o", "--output", default=None, metavar="PNG",
                     help="output file (default RECORD/replay.png)")
    rep.set_defaults(func=_replay)


def _demo(args: argparse.Namespace) -> int:
    from companion.demo import run_from_args

    return run_from_args(args)


def _panel(args: argparse.Namespace) -> int:
    from companion.panel.main import run_from_args

    return run_from_args(args)


def _add_demo(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    # The options are declared here, not imported, so that building the parser imports
    # nothing of the companion.
    from pathlib import Path

    demo = sub.add_parser(
        "demo", help="the whole stack on this machine: fake FCU, MQTT broker (embedded), "
                     "companion and pilot panel; --scripted flies a TSLS landing unattended")
    demo.add_argument("--scripted", action="store_true",
                      help="fly take-off → ready-to-align → TSLS landing with nobody at the "
                           "panel, print the outcome and exit (0: landed successfully)")
    demo.add_argument("--mqtt", default=None, metavar="HOST:PORT",
                      help="use this MQTT broker (default: start an embedded one)")
    demo.add_argument("--host", default="127.0.0.1",
                      help="panel bind address (default 127.0.0.1; 0.0.0.0 for the field Wi-Fi)")
    demo.add_argument("--port", type=int, default=8080,
                      help="panel port (default 8080; 0: any free port)")
    demo.add_argument("--token", default=None,
                      help="pilot token (default: $LINELANDER_PANEL_TOKEN or a random one)")
    demo.add_argument("--strategy", default="TSLS", choices=("TSLS", "DLS"),
                      help="strategy of the scripted landing (default TSLS)")
    demo.add_argument("--wind-kmh", type=float, default=5.0,
                      help="mean crosswind, km/h (default 5)")
    demo.add_argument("--sigma-kmh", type=float, default=1.0,
                      help="turbulence standard deviation, km/h (default 1)")
    demo.add_argument("--seed", type=int, default=3, help="simulator seed (default 3)")
    demo.add_argument("--records", type=Path, default=None, metavar="DIR",
                      help="flight-record folder (default: a fresh temporary folder)")
    demo.add_argument("--timeout-s", type=float, default=300.0,
                      help="give up the scripted flight after this long (default 300 s)")
    demo.add_argument("-v", "--verbose", action="store_true", help="the services' info logs")
    demo.set_defaults(func=_demo)
    panel = sub.add_parser(
        "panel", help="the companion service with its pilot panel (LINELANDER_PANEL_* "
                      "variables: host, port, token)")
    panel.add_argument("--config", default=None, metavar="FILE",
                       help="companion settings file (as for `linelander companion`)")
    panel.set_defaults(func=_panel)


def _add_envelope(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    # envelope.cli imports only argparse at module level; each action imports the study.
    from envelope.cli import add_arguments

    add_arguments(sub)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for tests and docs)."""
    parser = argparse.ArgumentParser(prog="linelander", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    hover = sub.add_parser(
        "hover", help="simulate the drone holding position in turbulent crosswind")
    hover.add_argument("--wind-kmh", type=_non_negative_float, default=20.0,
                       help="mean wind speed at the conductor height, km/h (default 20)")
    hover.add_argument("--sigma-kmh", type=_non_negative_float, default=3.6,
                       help="turbulence standard deviation, km/h (default 3.6)")
    hover.add_argument("--from-deg", type=float, default=90.0,
                       help="direction the wind comes from, deg clockwise from north "
                            "(default 90: across a north-south conductor)")
    hover.add_argument("--seconds", type=_positive_float, default=30.0,
                       help="simulated duration, s (default 30)")
    hover.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    hover.set_defaults(func=_hover)
    _add_companion(sub)
    _add_sim(sub)
    _add_demo(sub)
    _add_envelope(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    return func(args)


if __name__ == "__main__":
    sys.exit(main())
