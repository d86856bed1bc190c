"""`catgait gaits`: the shipped gait library (feasible fixed-speed gaits over the speed range)."""

from __future__ import annotations

import argparse
import json
import sys

from service.cli import CLIError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("gaits", help="list the shipped gait library (fixed-speed gaits found by catgait's search)")
    p.add_argument("name", nargs="?", help="one gait: print it as a genome file for `catgait evaluate --genome`")
    p.add_argument("--json", action="store_true", help="print a JSON list: name, speed, torque, x, ...")
    p.set_defaults(func=cmd_gaits)


def cmd_gaits(args: argparse.Namespace) -> int:
    from catgait_core.gaits import gait_library, library_gait

    if args.name:
        try:
            g = library_gait(args.name)
        except KeyError as exc:
            raise CLIError(str(exc.args[0])) from None
        print(json.dumps({"name": g.name, "x": [float(v) for v in g.x], "problem_config": g.problem_config}))
        return 0
    gaits = gait_library()
    if args.json:
        json.dump([g.to_dict() for g in gaits], sys.stdout)
        sys.stdout.write("\n")
        return 0
    if not gaits:
        print("the gait library is empty")
        return 0
    print(f"{'name':<10} {'speed m/s':>9} {'Γ_T':>9} {'duty':>6} {'stride m':>8}  source")
    for g in gaits:
        duty = g.metrics.get("duty_mean")
        stride = g.metrics.get("stride_length")
        print(f"{g.name:<10} {g.speed:>9.3f} {g.torque:>9.2f} {_fmt(duty):>6} {_fmt(stride):>8}  {g.source}")
    return 0


def _fmt(value: object) -> str:
    return f"{value:.3f}" if isinstance(value, (int, float)) else "—"
