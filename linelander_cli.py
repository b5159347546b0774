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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    return func(args)


if __name__ == "__main__":
    sys.exit(main())
