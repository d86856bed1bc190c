"""What a client needs to build and read jobs without reading the source: each problem's options
(name, type, default, bounds, meaning, unit), its objectives (label, unit, display sign) and
constraints, and what the API refuses in a job's problem_config. `GET /api/problems` (routes/system.py)
serves it; the dashboard and `catgait problems` take all of it from there.

Types and defaults are read from the problem classes' signatures at run time, so they follow the
science code; meanings, units and bounds are written here once. An option the science code gains
without an entry here is still listed (meaning "undocumented") rather than hidden.
"""

from __future__ import annotations

import inspect
import typing
from functools import cache
from typing import Any

from catgait_core.problems.registry import PROBLEM_NAMES, make_problem, problem_class

# problem_config keys a client may not set through the API: they are hooks for trusted local code
# (ZDT's `eval_log` makes the evaluating process append to a file path of the caller's choosing)
SERVER_ONLY_CONFIG = {"eval_log": "it makes the server write to a file of the caller's choosing"}
MAX_CONFIG_N_VAR = 10_000  # a larger ZDT allocates gigabytes before any check could refuse it
MAX_CONFIG_EVAL_DELAY = 10.0  # s per evaluation: a test/demo knob, not a way to park a runner for hours

# option -> (meaning, unit, lower bound, upper bound); bounds None where open
_OPTIONS: dict[str, tuple[str, str | None, float | None, float | None]] = {
    "seconds": ("trial length of one rollout (set it with the job's trial_seconds)", "s", 0.0, None),
    "lateral_sequence": ("restrict the genome to lateral-sequence walks (touchdown order FL, HR, FR, HL)", None,
                         None, None),
    "max_lateral_drift": ("largest sideways drift of the body that is still feasible", "m", 0.0, None),
    "drift_per_metre": ("extra sideways drift allowed per metre walked (a heading error costs a fast gait more "
                        "metres of drift)", "m/m", 0.0, None),
    "repair_stride": ("shrink the stride and stance motion of unreachable offspring until one cycle is reachable",
                      None, None, None),
    "speed_min": ("lower bound of the target speed: pins a search to a speed window (null: the genome's bound)",
                  "m/s", 0.1, 3.5),
    "speed_max": ("upper bound of the target speed (null: the genome's bound)", "m/s", 0.1, 3.5),
    "seeds": ("what --seed-reference puts in generation 1: reference | ladder (the reference scaled to "
              "0.25-3 m/s) | library (the shipped gait library) | a list of 43-number genomes (e.g. another job's "
              "front)", None, None, None),
    "speed_push": ("fraction of offspring whose target speed is raised by up to speed_push_step (grows the "
                   "fast end of a front inside one job; 0: off)", "-", 0.0, 1.0),
    "speed_push_step": ("largest relative raise of a pushed offspring's target speed", "-", 0.0, 1.0),
    "speed_push_keep": ("what a pushed offspring keeps: stride (its cycle quickens) | cadence (its stride grows "
                        "with its speed, each stance re-centred under its hip)", None, None, None),
    "stride_push": ("fraction of offspring whose stride is lengthened by up to stride_push_step at the same speed, "
                    "each stance re-centred (lowers the swing's peak acceleration; 0: off)", "-", 0.0, 1.0),
    "stride_push_step": ("largest relative lengthening of a pushed offspring's stride", "-", 0.0, 1.0),
    "warmup": ("seconds the controller runs at the start speed before the trial (its hidden state settles)", "s",
               0.0, None),
    "max_saturated_fraction": ("largest fraction of the trial a joint may spend at the motor force limit", "-",
                               0.0, 1.0),
    "joint_speed_limit": ("if set, a constraint on the peak joint speed (null: no such constraint)", "rad/s",
                          0.0, None),
    "sim": ("simulation settings (dt, solver, gains, force_limit, friction, fall thresholds); frozen in the job",
            None, None, None),
    "speed_start": ("target speed at the start of the variable-speed profile", "m/s", 0.0, None),
    "speed_end": ("target speed at the end of the variable-speed profile", "m/s", 0.0, None),
    "duty_generator": ("PG-CPG duty generator the genome was calibrated for: narrow (duty 0.62-0.90) | wide "
                       "(0.40-0.85, for fast gaits); from `catgait init-cpg`", None, None, None),
    "period_model": ("stride period as a function of speed (from `catgait init-cpg`)", None, None, None),
    "init_genome": ("the 2407-parameter genome the initial population is spread around", None, None, None),
    "seed_count": ("how many initial members are copies of init_genome (with seed_spread noise)", None, 0, None),
    "seed_spread": ("standard deviation of the noise added to the seeded copies", None, 0.0, None),
    "speed_window": ("averaging window of the measured body speed", "s", 0.0, None),
    "velocity_window": ("averaging window of the velocity fed to the network", "s", 0.0, None),
    "n_var": ("number of decision variables", None, 2, MAX_CONFIG_N_VAR),
    "eval_delay": ("seconds each evaluation sleeps (a test and demo knob)", "s", 0.0, MAX_CONFIG_EVAL_DELAY),
}

# objective -> (label, unit, display sign: shown value = sign x stored, minimised, value)
_OBJECTIVES: dict[str, tuple[str, str, int]] = {
    "torque": ("Torque objective", "N²·m²", 1),
    "speed": ("Speed", "m/s", -1),
    "speed_error": ("Speed error", "m/s", 1),
}
_CONSTRAINTS: dict[str, str] = {
    "fall": "the body fell (share of the trial lost), or how close it came",
    "lateral_drift": "sideways drift beyond max_lateral_drift (m)",
    "reachability": "the planned toe path leaves the leg's workspace (not simulated then)",
    "torque_limit": "time at the motor force limit beyond max_saturated_fraction",
    "joint_speed": "peak joint speed beyond joint_speed_limit (rad/s)",
}
METRIC_UNITS: dict[str, str] = {
    "mean_speed": "m/s", "target_speed": "m/s", "distance": "m", "duration": "s", "planned_duration": "s",
    "fall_time": "s", "mechanical_power": "W", "lateral_drift": "m", "peak_torque": "N·m",
    "peak_joint_speed": "rad/s", "stride_frequency": "Hz", "stride_length": "m", "reach_violation": "m",
}


def _type_name(annotation: Any) -> str:
    text = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", str(annotation))
    text = str(text).replace("typing.", "")
    return {"dict[str, Any] | None": "object | null", "list[float] | None": "array | null",
            "float | None": "number | null", "float": "number", "int": "integer", "bool": "boolean",
            "str | None": "string | null", "str": "string"}.get(text, text)


def options(name: str) -> list[dict[str, Any]]:
    """The problem_config keys problem `name` accepts through the API, from its constructor."""
    cls = problem_class(name)
    try:
        hints = typing.get_type_hints(cls.__init__)
    except Exception:  # noqa: BLE001 - unresolvable annotations: fall back to their text
        hints = {}
    out = []
    for p in inspect.signature(cls.__init__).parameters.values():
        if p.name in ("self", "name") or p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL) or p.name in SERVER_ONLY_CONFIG:
            continue
        meaning, unit, lo, hi = _OPTIONS.get(p.name, ("undocumented", None, None, None))
        default = None if p.default is inspect.Parameter.empty else p.default
        if p.name == "sim":  # the simulation settings a job gets when it names none (frozen into the job)
            default = description(name).get("config", {}).get("sim", default)
        out.append({"name": p.name, "type": _type_name(hints.get(p.name, p.annotation)), "default": default,
                    "minimum": lo, "maximum": hi, "meaning": meaning, "unit": unit,
                    "job_field": "trial_seconds" if p.name == "seconds" else None})
    return out


@cache
def description(name: str) -> dict[str, Any]:
    """The default-configured problem's names (objectives, constraints, variables) and frozen config."""
    return make_problem(name).describe()


def objectives(names: list[str]) -> list[dict[str, Any]]:
    out = []
    for n in names:
        label, unit, sign = _OBJECTIVES.get(n, (n, "", 1))
        shown = f"{label} ({unit})" if unit else label
        stored = f"{n} ({'−' if sign < 0 else ''}{unit or '-'}, minimised)"
        out.append({"name": n, "label": label, "unit": unit, "display_sign": sign, "axis_title": shown,
                    "stored_title": stored})
    return out


def constraints(names: list[str]) -> list[dict[str, str]]:
    return [{"name": n, "meaning": _CONSTRAINTS.get(n, "undocumented")} for n in names]


def config_help(name: str, unknown: list[str]) -> str:
    """One line: which keys were not understood and which ones the problem takes."""
    valid = ", ".join(o["name"] for o in options(name))
    return f"unknown key(s) for {name}: {', '.join(sorted(unknown))}; valid keys: {valid}"


def check_api_config(problem: str, config: dict[str, Any]) -> None:
    """What the API refuses in a job's problem_config beyond the spec's own rules (ValueError names the
    key): server-only hooks, sizes that would exhaust the server, keys the problem does not take."""
    for key, why in SERVER_ONLY_CONFIG.items():
        if key in config:
            raise ValueError(f"problem_config.{key}: not accepted through the API ({why})")
    n_var = config.get("n_var")
    if isinstance(n_var, (int, float)) and not isinstance(n_var, bool) and abs(n_var) > MAX_CONFIG_N_VAR:
        raise ValueError(f"problem_config.n_var: at most {MAX_CONFIG_N_VAR} through the API, got {n_var}")
    if problem in PROBLEM_NAMES:
        known = {o["name"] for o in options(problem)}
        unknown = [k for k in config if k not in known]
        if unknown:
            raise ValueError(f"problem_config: {config_help(problem, unknown)}")
    delay = config.get("eval_delay")
    if isinstance(delay, (int, float)) and not isinstance(delay, bool) and delay > MAX_CONFIG_EVAL_DELAY:
        raise ValueError(f"problem_config.eval_delay: at most {MAX_CONFIG_EVAL_DELAY} s via the API, got {delay}")
