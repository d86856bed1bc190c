"""benchmarks/nsga2_step.py runs both drivers over the same generations and checks them equal."""

from __future__ import annotations

import re

import pytest

from tests.benchmarks.loader import load


def test_both_drivers_run_the_same_generations(capsys: pytest.CaptureFixture[str]) -> None:
    bench = load("benchmarks/nsga2_step.py")
    assert bench.main(["--pop", "40", "--genes", "43", "--generations", "3"]) == 0
    line = capsys.readouterr().out.strip()
    assert re.fullmatch(r"genes=43 pop=40 generations=3 .* ask: pymoo=[0-9.]+ ours=[0-9.]+ ratio=[0-9.]+ "
                        r"tell: pymoo=[0-9.]+ ours=[0-9.]+ ratio=[0-9.]+ identical=yes", line), line


def test_bad_options_exit_with_a_message(capsys: pytest.CaptureFixture[str]) -> None:
    bench = load("benchmarks/nsga2_step.py")
    assert bench.main(["--genes", "44"]) == 2
    assert bench.main(["--genes", "x"]) == 2
    assert bench.main(["--pop", "2"]) == 2
    assert "nsga2_step:" in capsys.readouterr().err
