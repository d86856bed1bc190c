"""The CLI in a pipeline whose reader has gone (`catgait status --json | head`): a quiet exit, no
BrokenPipeError traceback."""

from __future__ import annotations

import os
import subprocess
import sys

from tests.service.helpers import REPO


def test_a_closed_pipe_is_a_quiet_exit() -> None:
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the CLI writes a byte: every write gets EPIPE
    try:
        r = subprocess.run([sys.executable, "-m", "service.cli", "urdf"], stdout=write_end, stderr=subprocess.PIPE,
                           text=True, timeout=120, cwd=str(REPO))
    finally:
        os.close(write_end)
    assert "Traceback" not in r.stderr and "BrokenPipeError" not in r.stderr, r.stderr
    assert r.returncode == 141
