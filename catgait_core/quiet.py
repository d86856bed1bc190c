"""Silence PyBullet's C-level prints ("pybullet build time", "switched solver") on stdout.

They go straight to file descriptor 1, so a `--json` caller would read them as output; we point fd 1
at /dev/null around the few calls that print.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator

__all__ = ["pybullet", "quiet_stdout"]


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    try:
        sys.stdout.flush()
        fd = sys.stdout.fileno() if hasattr(sys.stdout, "fileno") else 1
    except (OSError, ValueError, AttributeError):
        fd = 1
    try:
        saved = os.dup(fd)
    except OSError:  # no real fd 1 (some embedded runners): nothing to silence
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        _flush_c_stdio()  # C's buffered stdout must drain into /dev/null, not after we restore fd 1
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


def _flush_c_stdio() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # pragma: no cover - non-glibc platforms
        pass


with quiet_stdout():
    import pybullet  # imported once here, silently; every module takes it from here
