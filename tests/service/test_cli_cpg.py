"""`catgait init-cpg` and `catgait evaluate --genome FILE --profile` for a 2407-gene CPG+GRU genome, as
real `catgait` subprocesses: the written file, its period model reaching the problem, one-line errors."""

from __future__ import annotations

import json
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from catgait_core import genome as fixed_genome
from catgait_core import make_problem
from catgait_core.cpg import genome as cg
from catgait_core.reference import reference_params
from service.cli import main
from service.jobs.spec import validate_job
from tests.service.helpers import REPO, catgait_cmd

pytestmark = pytest.mark.timeout(180)

PROFILE = "0.6:0.9:0.5"  # m/s, m/s, s: a short trial between the two anchor speeds


def run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(catgait_cmd(*args), capture_output=True, text=True, cwd=str(REPO), timeout=timeout)


def one_line_error(capsys: pytest.CaptureFixture, argv: list[str], *needles: str) -> None:
    """The CLI's own entry point in this process (a subprocess per case costs ~4 s of imports)."""
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("catgait: error:"), err
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.fixture(scope="module")
def gait_files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("gaits")
    slow = replace(reference_params(), speed=0.6)  # 0.5 s cycles: a 2 s fit holds several
    fast = replace(slow, speed=0.9, stride_length=0.4, duty=np.full(4, 0.7))
    a, b = d / "slow.json", d / "fast.json"
    a.write_text(json.dumps({"x": [float(v) for v in fixed_genome.encode(slow)]}))
    fv = fixed_genome.encode(fast)
    b.write_text(json.dumps({"variables": dict(zip(fixed_genome.VAR_NAMES, map(float, fv), strict=True))}))
    return a, b


@pytest.fixture(scope="module")
def init_file(gait_files: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("init") / "cpg.json"
    proc = run("init-cpg", "--genomes", str(gait_files[1]), str(gait_files[0]), "--epochs", "20",
               "--trial-seconds", "2", "--seconds-budget", "30", "--out", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    return out, json.loads(proc.stdout)


def test_init_cpg_from_two_genome_files(init_file: tuple[Path, dict]) -> None:
    out, summary = init_file
    data = json.loads(out.read_text())
    assert data["kind"] == "cpg-gru" and data["layout_version"] == cg.LAYOUT_VERSION
    x = cg.from_dict(data)
    assert x.shape == (cg.N_PARAMS,)
    xl, xu = cg.bounds()
    assert np.all((x >= xl) & (x <= xu))
    # the slower gait is the first anchor whatever the argument order; periods = stride / speed
    assert data["period_model"]["speeds"] == [0.6, 0.9]
    assert data["period_model"]["periods"] == pytest.approx([reference_params().stride_length / 0.6, 0.4 / 0.9])
    assert cg.decode(x).v_transition == pytest.approx(0.75)
    assert summary["epochs"] == 20 and summary["out"] == str(out)
    assert 0 < summary["loss"] < 5 and summary["cpu_s"] > 0 and summary["wall_s"] > 0


def test_init_cpg_prints_loss_and_time(gait_files: tuple[Path, Path], tmp_path: Path, capsys) -> None:
    out = tmp_path / "g.json"
    argv = ["init-cpg", "--genomes", str(gait_files[0]), str(gait_files[1]), "--epochs", "2", "--trial-seconds", "1"]
    assert main([*argv, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "loss (eq. 17)" in text and "CPU-s" in text and "2 epoch(s)" in text
    assert cg.from_dict(json.loads(out.read_text())).shape == (cg.N_PARAMS,)


def test_evaluate_profile_uses_the_files_period_model(init_file: tuple[Path, dict], tmp_path: Path) -> None:
    out, _ = init_file
    data = json.loads(out.read_text())
    proc = run("evaluate", "--genome", str(out), "--profile", PROFILE, "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["problem"] == "cpg-gru"
    trace = result["metrics"]["speed_trace"]
    assert trace["target"][0] == 0.6 and len(trace["target"]) == 5  # 0.5 s every 0.1 s
    # the same as building the problem with the file's period model in this process...
    problem = make_problem("cpg-gru", speed_start=0.6, speed_end=0.9, seconds=0.5, period_model=data["period_model"])
    ev = problem.evaluate(cg.from_dict(data))
    assert list(result["objectives"].values()) == ev.objectives.tolist()
    assert list(result["constraints"].values()) == ev.constraints.tolist()
    # ... and not what the default period model gives (a bare {"x": [...]} file carries none)
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps({"x": data["x"]}))
    other = run("evaluate", "--genome", str(bare), "--profile", PROFILE, "--json")
    assert other.returncode == 0, other.stderr
    assert json.loads(other.stdout)["objectives"] != result["objectives"]


@pytest.mark.parametrize(
    ("edit", "needles"),
    [
        (lambda d: d.update(layout_version=2), ("layout_version 2",)),
        (lambda d: d.update(period_model={"speeds": [1.0]}), ("period_model",)),
        (lambda d: d.update(period_model={"speeds": [2.0, 1.0], "periods": [0.3, 0.3]}), ("period_model",)),
        (lambda d: d.update(x=d["x"][:-1]), ("2406",)),
        (lambda d: d.update(kind="cpg-gru", x="nope"), ('"x"',)),
    ],
    ids=["layout", "period-short", "period-order", "shape", "x-type"],
)
def test_evaluate_bad_cpg_file_is_one_line_exit_2(init_file, tmp_path: Path, capsys, edit, needles) -> None:
    data = json.loads(init_file[0].read_text())
    edit(data)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    one_line_error(capsys, ["evaluate", "--genome", str(bad), "--profile", PROFILE], *needles)


def test_evaluate_bad_cpg_file_subprocess(init_file, tmp_path: Path) -> None:
    """The same through a real `catgait` process: exit status 2 and one line on stderr, no traceback."""
    data = json.loads(init_file[0].read_text())
    data["layout_version"] = 99
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    proc = run("evaluate", "--genome", str(bad), "--profile", PROFILE)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert proc.stderr.strip().splitlines() == [
        f"catgait: error: genome file {bad}: unsupported cpg-gru layout_version 99 (this code reads 1)"
    ]


def test_init_cpg_bad_inputs_are_one_line_exit_2(gait_files, init_file, tmp_path: Path, capsys) -> None:
    a, b = (str(p) for p in gait_files)
    out = str(tmp_path / "o.json")
    short = tmp_path / "short.json"
    short.write_text(json.dumps({"x": [0.1] * 42}))
    broken = tmp_path / "broken.json"
    broken.write_text('{"x": [1, 2,')
    one_line_error(capsys, ["init-cpg", "--genomes", a, str(short), "--out", out], "42 values")
    one_line_error(capsys, ["init-cpg", "--genomes", str(broken), b, "--out", out], "not valid JSON")
    one_line_error(capsys, ["init-cpg", "--genomes", a, str(tmp_path / "missing.json"), "--out", out], "cannot read")
    one_line_error(capsys, ["init-cpg", "--genomes", a, str(init_file[0]), "--out", out], "cpg-gru genome")
    one_line_error(capsys, ["init-cpg", "--genomes", a, a, "--epochs", "1", "--out", out], "different speeds")
    one_line_error(capsys, ["init-cpg", "--genomes", a, b, "--out", str(tmp_path / "no" / "o.json")], "does not exist")
    one_line_error(capsys, ["init-cpg", "--genomes", a, b, "--refine", "-1", "--out", out], "--refine")
    one_line_error(capsys, ["init-cpg", "--genomes", a, b, "--refine-torque-weight", "-1", "--out", out],
                   "--refine-torque-weight")
    one_line_error(capsys, ["init-cpg", "--genomes", a, b, "--refine-torque-tolerance", "nan", "--out", out],
                   "--refine-torque-tolerance")
    no_db = f"sqlite:///{tmp_path / 'none.sqlite'}"
    one_line_error(capsys, ["init-cpg", "--from-job", "7", "--db", no_db, "--out", out], "job 7")
    assert not Path(out).exists()


def test_init_cpg_from_job_reads_the_database(tmp_path: Path, capsys) -> None:
    """--from-job against a real completed fixed-speed job (serial `catgait run-job`): its last population
    has one feasible member (the seeded reference walk), so the pick fails with one line; a job of
    another problem and a job not yet run are refused the same way."""
    from service.storage import repository as repo
    from service.storage.engine import dispose_engines, get_engine, session_factory
    from service.storage.migrate import upgrade

    db = f"sqlite:///{tmp_path / 'jobs.sqlite'}"
    upgrade(db)
    fixed = {"problem": "fixed-speed", "pop_size": 6, "generations": 2, "seed": 3, "seed_with_reference": True,
             "trial_seconds": 1.0}
    with session_factory(get_engine(db))() as s:
        done_id = repo.create_job(s, job=validate_job(fixed)).id
        queued_id = repo.create_job(s, job=validate_job(fixed)).id
        zdt = validate_job({"problem": "zdt1", "pop_size": 4, "generations": 1, "seed": 1})
        zdt_id = repo.create_job(s, job=zdt).id
    proc = run("run-job", "--db", db, "--job", str(done_id))
    assert proc.returncode == 0, proc.stderr
    out = str(tmp_path / "o.json")
    one_line_error(capsys, ["init-cpg", "--from-job", str(done_id), "--db", db, "--out", out],
                   f"job {done_id}: 1 feasible member(s) in generation 2")
    one_line_error(capsys, ["init-cpg", "--from-job", str(queued_id), "--db", db, "--out", out], "queued")
    one_line_error(capsys, ["init-cpg", "--from-job", str(zdt_id), "--db", db, "--out", out], "'zdt1' job")
    one_line_error(capsys, ["init-cpg", "--from-job", "999", "--db", db, "--out", out], "999")
    assert not Path(out).exists()
    dispose_engines()


def test_init_cpg_from_job_initialises_from_two_feasible_members(tmp_path: Path) -> None:
    """--from-job end to end: a real fixed-speed job (serial `catgait run-job`, generation 1 seeded with
    the reference walk and the speed ladder up to 0.8 m/s), then `catgait init-cpg --from-job`: the
    genome file's anchors are two feasible members of the job's last population, the ones nearest the
    requested speeds."""
    from service.storage import reads
    from service.storage import repository as repo
    from service.storage.engine import dispose_engines, get_engine, session_factory
    from service.storage.migrate import upgrade

    db = f"sqlite:///{tmp_path / 'jobs.sqlite'}"
    upgrade(db)
    spec = {"problem": "fixed-speed", "pop_size": 4, "generations": 1, "seed": 11, "seed_with_reference": True,
            "trial_seconds": 1.0, "problem_config": {"seeds": "ladder", "speed_max": 0.8}}
    with session_factory(get_engine(db))() as s:
        job_id = repo.create_job(s, job=validate_job(spec)).id
    proc = run("run-job", "--db", db, "--job", str(job_id))
    assert proc.returncode == 0, proc.stderr
    with session_factory(get_engine(db))() as s:
        pop = reads.get_population(s, job_id=job_id)
    dispose_engines()
    feasible = np.flatnonzero(pop.CV <= 0)
    assert feasible.size >= 2  # the seeds walk their 1 s trials
    achieved = -pop.F[feasible, 1]
    out = tmp_path / "cpg.json"
    proc = run("init-cpg", "--from-job", str(job_id), "--db", db, "--speeds", "0.3", "0.75", "--epochs", "5",
               "--trial-seconds", "1", "--out", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    x = cg.from_dict(data)
    assert x.shape == (cg.N_PARAMS,) and json.loads(proc.stdout)["epochs"] == 5
    i_speed = fixed_genome.VAR_NAMES.index("speed")
    first = feasible[np.argmin(np.abs(achieved - 0.3))]
    rest = feasible[feasible != first]
    second = rest[np.argmin(np.abs(-pop.F[rest, 1] - 0.75))]
    assert data["period_model"]["speeds"] == sorted([pop.X[first, i_speed], pop.X[second, i_speed]])


def test_evaluate_uses_the_files_duty_generator(capsys) -> None:
    """A genome calibrated for the wide duty generator is evaluated with it (the file says so)."""
    from catgait_core.cpg import anchors

    path = REPO / "catgait_core" / "data" / "cpg_anchors" / anchors.FAST_REFINED
    capsys.readouterr()
    assert main(["evaluate", "--genome", str(path), "--profile", "1:2:0.5", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    data = json.loads(path.read_text())
    x = cg.from_dict(data)
    wide = make_problem("cpg-gru", speed_start=1, speed_end=2, seconds=0.5, **cg.problem_config_of(data)).evaluate(x)
    narrow = make_problem("cpg-gru", speed_start=1, speed_end=2, seconds=0.5,
                          period_model=data["period_model"]).evaluate(x)
    assert list(result["objectives"].values()) == wide.objectives.tolist() != narrow.objectives.tolist()
