"""The docker files, checked as far as a machine without a Docker engine allows.

Run here: `docker-compose config` (parses and interpolates the compose file), hadolint on the
Dockerfile, and structural checks. Not run here: `docker build` and `docker compose up` (no engine).
"""

import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker" / "compose.yaml"
DOCKERFILE = ROOT / "docker" / "Dockerfile"


def test_compose_has_postgres_coordinator_and_scalable_workers():
    spec = yaml.safe_load(COMPOSE.read_text())
    services = spec["services"]
    assert set(services) == {"postgres", "coordinator", "worker"}
    for name, svc in services.items():
        assert "healthcheck" in svc, f"{name} has no health check"
    assert "pgdata:/var/lib/postgresql/data" in services["postgres"]["volumes"]
    assert "pgdata" in spec["volumes"]
    worker = services["worker"]
    assert "container_name" not in worker and "ports" not in worker  # --scale worker=N must work
    assert "coordinator:6379" in worker["command"]
    env = services["coordinator"]["environment"]
    assert env["CATGAIT_DB_URL"].startswith("postgresql://")
    assert "serve" in " ".join(services["coordinator"]["command"])


@pytest.mark.skipif(shutil.which("docker-compose") is None, reason="docker-compose client not installed")
def test_compose_config_validates():
    r = subprocess.run(["docker-compose", "-f", str(COMPOSE), "config", "-q"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_dockerfile_installs_cpu_torch_and_every_package():
    text = DOCKERFILE.read_text()
    assert "torch==2.13.0" in text and "whl/cpu" in text
    for pkg in ("catgait_core", "workers", "service", "db"):
        assert f"COPY {pkg} " in text
    assert 'ENTRYPOINT ["catgait"]' in text


def test_hadolint_passes():
    hadolint = shutil.which("hadolint") or str(Path(__import__("sys").executable).parent / "hadolint")
    if not Path(hadolint).exists():
        pytest.skip("hadolint not installed")
    r = subprocess.run([hadolint, "--config", str(ROOT / "docker" / ".hadolint.yaml"), str(DOCKERFILE)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_ray_auth_settings_reach_every_ray_process():
    """Token auth only works if the head, the coordinator's driver and the workers agree on it."""
    services = yaml.safe_load(COMPOSE.read_text())["services"]
    for name in ("coordinator", "worker"):
        env = services[name]["environment"]
        assert "RAY_AUTH_MODE" in env and "RAY_AUTH_TOKEN" in env, name
