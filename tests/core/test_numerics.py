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
