"""`catgait evaluate`, `catgait urdf`: the science of catgait_core from the command line."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from service.cli import CLIError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="evaluate one gait genome in PyBullet and print its results")
    add_genome_options(p, genome='{"variables": {...}} or {"x": [...]}', seconds="trial length (default 5 s)",
                       profile="speed profile for a 2407-parameter CPG+GRU genome (default 1:2:8)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_evaluate)

    d = sub.add_parser("demo", help="the README's main job: serve + submit a short fixed-speed job + follow it")
    from service.cli.demo import add_arguments as _demo_arguments

    _demo_arguments(d)
    d.set_defaults(func=cmd_demo)

    u = sub.add_parser("urdf", help="print the rover's URDF (generated from the thesis tables)")
    u.set_defaults(func=cmd_urdf)


def _finite(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CLIError(f"{what} must be a number, got {value!r}")
    f = float(value)
    if not math.isfinite(f):
        raise CLIError(f"{what} is not finite ({value!r})")
    return f


def load_genome_file(path: str) -> tuple[str, np.ndarray]:
    """Read a genome file; returns (kind, vector) with kind 'fixed-speed' or 'cpg-gru'."""
    kind, x, _ = load_genome_file_config(path)
    return kind, x


def load_genome_file_config(path: str) -> tuple[str, np.ndarray, dict[str, Any]]:
    """`load_genome_file` plus the problem config the file carries (a cpg-gru file's period model, a
    gait file's evaluation settings).

    A file with "kind": "cpg-gru" (what `catgait init-cpg` writes) must have the layout version this
    code reads; its optional "period_model" and "duty_generator" become the problem's options.
    """
    from catgait_core import genome

    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise CLIError(f"cannot read genome file {path}: {exc.strerror or exc}") from None
    try:
        data = json.loads(text, parse_constant=lambda c: float(c))
    except json.JSONDecodeError as exc:
        raise CLIError(f"genome file {path} is not valid JSON: {exc.msg} at line {exc.lineno}") from None
    if not isinstance(data, dict) or not ({"variables", "x"} & set(data)):
        raise CLIError(f'genome file {path} must be an object with "variables" or "x"')
    if "variables" in data:
        values = data["variables"]
        if not isinstance(values, dict):
            raise CLIError('"variables" must be an object {name: value}')
        for name, v in values.items():
            _finite(v, f"variable {name}")
        try:
            return "fixed-speed", genome.from_mapping(values), {}
        except ValueError as exc:
            raise CLIError(str(exc)) from None
    x = data["x"]
    if not isinstance(x, list):
        raise CLIError('"x" must be a list of numbers')
    vec = np.array([_finite(v, f"x[{i}]") for i, v in enumerate(x)], dtype=np.float64)
    if data.get("kind", "cpg-gru") == "cpg-gru" and ("kind" in data or "layout_version" in data):
        from catgait_core.cpg import genome as cg
        from catgait_core.problems.base import GenomeError

        try:
            vec = cg.from_dict(data)
            config: dict[str, Any] = cg.problem_config_of(data)
        except GenomeError as exc:
            raise CLIError(f"genome file {path}: {str(exc).splitlines()[0]}") from None
        return "cpg-gru", vec, config
    if vec.size == genome.N_VAR:
        # a gait file (`catgait gaits NAME`) carries the settings it was evaluated under
        fixed_config = data.get("problem_config", {})
        if not isinstance(fixed_config, dict):
            raise CLIError(f'genome file {path}: "problem_config" must be an object')
        return "fixed-speed", vec, dict(fixed_config)
    from catgait_core.cpg.genome import N_PARAMS as CPG_N
    if vec.size == CPG_N:
        return "cpg-gru", vec, {}
    raise CLIError(f'"x" has {vec.size} values; a fixed-speed genome has {genome.N_VAR}, a CPG+GRU genome {CPG_N}')


def _print_human(result: dict[str, Any]) -> None:
    print("objectives")
    for k, v in result["objectives"].items():
        print(f"  {k:<14} {v: .6g}")
    print(f"constraints (feasible when <= 0): {'feasible' if result['feasible'] else 'INFEASIBLE'}")
    for k, v in result["constraints"].items():
        print(f"  {k:<14} {v: .6g}{'  <- violated' if v > 0 else ''}")
    print("metrics")
    for k, v in result["metrics"].items():
        print(f"  {k:<20} {v:.6g}" if isinstance(v, float) else f"  {k:<20} {v}")


def add_genome_options(p: argparse.ArgumentParser, *, genome: str, seconds: str, profile: str) -> None:
    """The options `problem_and_genome` reads (--reference/--genome, --seconds, --profile), declared
    once for every command that takes a genome; each command words its own help."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--reference", action="store_true", help="the built-in reference walk")
    src.add_argument("--genome", metavar="FILE.json", help=genome)
    p.add_argument("--seconds", type=float, default=None, help=seconds)
    p.add_argument("--profile", default=None, metavar="V0:V1:SECONDS", help=profile)


def problem_and_genome(args: argparse.Namespace) -> tuple[Any, np.ndarray]:
    """The problem and validated genome named by --reference/--genome, --seconds and --profile.

    Shared by `evaluate` and `replay`; every bad input is a CLIError (one line, exit 2)."""
    from catgait_core import make_problem
    from catgait_core.problems.base import GenomeError
    from catgait_core.reference import reference_genome

    if args.seconds is not None and not (math.isfinite(args.seconds) and args.seconds > 0):
        raise CLIError(f"--seconds must be a positive number, got {args.seconds}")
    kind, x, file_config = (
        ("fixed-speed", reference_genome(), {}) if args.reference else load_genome_file_config(args.genome)
    )
    config: dict[str, Any] = dict(file_config)
    if kind == "cpg-gru":
        config.update(_profile_config(args.profile))
    elif args.profile is not None:
        raise CLIError("--profile applies to a 2407-parameter CPG+GRU genome only")
    if args.seconds is not None and kind == "fixed-speed":
        config["seconds"] = args.seconds
    try:
        problem = make_problem(kind, **config)
    except ValueError as exc:  # e.g. a period model a cpg-gru problem cannot use
        raise CLIError(f"{args.genome or 'genome'}: {str(exc).splitlines()[0]}") from None
    try:
        return problem, problem.check_genome(x)
    except GenomeError as exc:
        raise CLIError(str(exc)) from None


def cmd_evaluate(args: argparse.Namespace) -> int:
    problem, x = problem_and_genome(args)
    kind = problem.name
    ev = problem.evaluate(x)
    d = ev.to_dict()
    result = {
        "problem": kind,
        "objectives": dict(zip(problem.objective_names, d["objectives"], strict=True)),
        "constraints": dict(zip(problem.constraint_names, d["constraints"], strict=True)),
        "feasible": ev.feasible,
        "metrics": d["metrics"],
    }
    if args.json:
        print(json.dumps(result))
    else:
        _print_human(result)
    return 0


def _profile_config(profile: str | None) -> dict[str, Any]:
    if profile is None:
        return {}
    parts = profile.split(":")
    if len(parts) != 3:
        raise CLIError(f"--profile must be V0:V1:SECONDS, got {profile!r}")
    try:
        v0, v1, secs = (float(p) for p in parts)
    except ValueError:
        raise CLIError(f"--profile must be three numbers V0:V1:SECONDS, got {profile!r}") from None
    if not all(math.isfinite(v) for v in (v0, v1, secs)) or secs <= 0 or v0 <= 0 or v1 <= 0:
        raise CLIError(f"--profile needs positive finite speeds and seconds, got {profile!r}")
    return {"speed_start": v0, "speed_end": v1, "seconds": secs}


def cmd_urdf(args: argparse.Namespace) -> int:
    from catgait_core.rover import urdf

    print(urdf(), end="")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """Start the service on the embedded default, run a short fixed-speed job, follow it, show the dashboard."""
    from service.cli.demo import run_demo

    return run_demo(args)
