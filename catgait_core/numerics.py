"""One floating-point profile on every x86-64 machine, so a genome gives the same bits everywhere.

An open-loop gait is chaotic in its last bits: a rollout whose joint targets differ by one ulp drifts
apart within seconds, and a gait that walks on one machine can fall on another. numpy, PyTorch and MKL
pick their kernels by CPU at run time; their AVX-512 kernels of exp, sin, tanh, … round differently
from the AVX2 ones, so the library's gaits and the shipped CPG genomes, measured bit for bit, would
hold only on the kind of CPU they were found on. The profile below makes every machine with AVX2 run
the AVX2 kernels: numpy's AVX-512 dispatch targets off, numpy's OpenBLAS on its Haswell kernels
(OpenBLAS picks kernels by CPU model, so an AMD and an Intel AVX2 machine differ without it), PyTorch's
ATen at its AVX2 capability, MKL in its AVX2 conditional-reproducibility mode. MKL is pinned but not
trusted: its kernels still differ between vendors, so the rollout path makes no MKL call at all
(the CPG+GRU controller avoids torch's matmul and tanh, see `catgait_core.cpg.ptrnn`); only the
gradient fit of `catgait init-cpg` uses MKL, and its result is reproducible on one kind of CPU.
Each library reads its setting once, when it is imported,
so `pin_environment()` must run before numpy or torch are imported: `import catgait_core` does it
(setting only what the user has not set), and processes started afterwards (pool processes, a local
Ray and its workers, `catgait worker`) inherit it. This module imports nothing heavy for that reason.

Measured: on an AVX2 machine (AMD EPYC) the numpy/ATen part of the profile changes nothing; a library
gait's objectives differ between an AVX-512 and an AVX2 machine without it, and with it the gait
library, found on the AMD machine, re-evaluates bit for bit on an Intel AVX-512 machine. That machine
also showed the two holes closed since: the calibration's least squares (OpenBLAS's Zen and SkylakeX
kernels round differently: now pinned) and the controller's MKL calls (not reproducible across
vendors in any MKL mode tried: now gone). glibc's libm selects its FMA variants on both kinds, and
PyBullet's C++ has no CPU dispatch.
"""

from __future__ import annotations

import os
import sys

PINNED_ENV: dict[str, str] = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",  # numpy ≥ 2.4 names its AVX-512 targets so
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "AVX2",
    "OPENBLAS_CORETYPE": "Haswell",  # numpy's OpenBLAS: one kernel set on Intel and AMD alike
}


def pin_environment() -> list[str]:
    """Set the profile's variables the environment does not set yet; the names of those that were set
    too late (their library was imported before, so it runs on its own choice in this process)."""
    late = []
    for key, value in PINNED_ENV.items():
        if key in os.environ:
            continue
        os.environ[key] = value
        if _chose_otherwise(key):
            late.append(key)
    return late


def _chose_otherwise(key: str) -> bool:
    """Whether a library imported before the variable was set is running kernels the profile excludes
    (on a machine without AVX-512 it cannot be, so being late there costs nothing)."""
    if key.startswith("OPENBLAS"):  # read when numpy loads; which kernels it then chose is not exposed
        return "numpy" in sys.modules
    if key.startswith("NPY"):
        numpy = sys.modules.get("numpy")
        if numpy is None:
            return False
        from numpy._core._multiarray_umath import __cpu_features__  # type: ignore[import-not-found]

        return any(bool(__cpu_features__.get(f)) for f in PINNED_ENV[key].split())
    torch = sys.modules.get("torch")
    if torch is None or not hasattr(torch, "backends"):
        return False
    return bool(torch.backends.cpu.get_cpu_capability() not in ("AVX2", "DEFAULT", "NO AVX"))


def profile() -> dict[str, str | None]:
    """The profile's variables as this process sees them (None: unset)."""
    return {key: os.environ.get(key) for key in PINNED_ENV}


__all__ = ["PINNED_ENV", "pin_environment", "profile"]
