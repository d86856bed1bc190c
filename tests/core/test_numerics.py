"""The floating-point profile reaches every process that computes: set by `import catgait_core` when
unset, left alone when the user set it, and in force in PyTorch (which picks its kernels at import)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from catgait_core.numerics import PINNED_ENV

KEYS = sorted(PINNED_ENV)
PROBE = (
    "import catgait_core, json, os, torch; "
    f"print(json.dumps({{'env': {{k: os.environ.get(k) for k in {KEYS!r}}}, "
    "'torch': torch.backends.cpu.get_cpu_capability()}))"
)


def _probe(env: dict[str, str]) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=120,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_sets_the_profile_before_numpy_and_torch_load() -> None:
    env = {k: v for k, v in os.environ.items() if k not in PINNED_ENV}
    seen = _probe(env)
    assert seen["env"] == PINNED_ENV
    assert seen["torch"] in ("AVX2", "DEFAULT", "NO AVX")  # never an AVX-512 kernel set


def test_a_users_own_setting_is_kept() -> None:
    env = {**{k: v for k, v in os.environ.items() if k not in PINNED_ENV}, "ATEN_CPU_CAPABILITY": "default"}
    seen = _probe(env)
    assert seen["env"]["ATEN_CPU_CAPABILITY"] == "default" and seen["torch"] == "DEFAULT"
    assert seen["env"]["MKL_CBWR"] == PINNED_ENV["MKL_CBWR"]


# The controller's joint targets as bits, computed in a fresh process under a given environment.
TARGETS_PROBE = (
    "import catgait_core, hashlib, numpy as np; "
    "from catgait_core.cpg.ptrnn import WeightInit, batched_forward; "
    "rng = np.random.default_rng(3); "
    "w = np.stack([WeightInit(seed=s).sample() for s in (0, 1, 2)]); "
    "q = batched_forward(w, rng.normal(size=(600, 8))); "
    "print(hashlib.sha256(q.numpy().tobytes()).hexdigest())"
)


def _targets_digest(**overrides: str) -> str:
    env = {**os.environ, **PINNED_ENV, **overrides}
    out = subprocess.run([sys.executable, "-c", TARGETS_PROBE], env=env, capture_output=True, text=True,
                         timeout=300, check=True)
    return out.stdout.strip().splitlines()[-1]


def test_the_controllers_joint_targets_do_not_depend_on_mkl() -> None:
    """MKL's kernels differ between CPU vendors even in its reproducibility modes, so the CPG+GRU
    controller must make no MKL call: its targets are the same bits whatever code path MKL is told to
    take (on this machine the modes below round differently for a matmul or a tanh)."""
    digests = {mode: _targets_digest(MKL_CBWR=mode) for mode in ("AVX2", "COMPATIBLE", "AUTO", "SSE4_2")}
    assert len(set(digests.values())) == 1, digests


def test_the_controllers_joint_targets_do_not_depend_on_openblas() -> None:
    """numpy's OpenBLAS picks kernels by CPU model; the rollout path must not depend on it either."""
    assert _targets_digest(OPENBLAS_CORETYPE="Haswell") == _targets_digest(OPENBLAS_CORETYPE="Prescott")


def test_the_command_line_and_the_workers_pin_the_profile_first() -> None:
    """`catgait` (service.cli) and a Ray worker (workers) load numpy before any catgait_core import
    of theirs would; their packages import catgait_core first, so the profile is in force."""
    env = {k: v for k, v in os.environ.items() if k not in PINNED_ENV}
    for package in ("service.cli", "workers"):
        probe = (f"import warnings; warnings.simplefilter('error'); import {package}, json, os; "
                 f"print(json.dumps({{k: os.environ.get(k) for k in {KEYS!r}}}))")
        out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True,
                             timeout=120, check=True)
        assert json.loads(out.stdout.strip().splitlines()[-1]) == PINNED_ENV, package
