"""The deployment files, checked without a Docker engine: hadolint on the Dockerfile, the compose
specification's JSON schema on docker-compose.yml, and the settings they pass against the
service's own Settings. nginx and its config: tests/service/test_service_nginx.py."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from service.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
DOCKERFILE = ROOT / "Dockerfile"
COMPOSE = ROOT / "docker-compose.yml"
NGINX_CONF = ROOT / "service" / "deploy" / "nginx.conf"
START = ["python", "-m", "service", "--host", "0.0.0.0", "--port", "8000"]
_VARIABLE = re.compile(r"\$\{(\w+)(?::-([^}]*))?\}")


def tool(name: str) -> str:
    """The path of a command-line tool of the test extra (or of apt), skipped unless CI is set."""
    found = shutil.which(name) or shutil.which(name, path=str(Path(sys.executable).parent))
    if found is None:
        if os.environ.get("CI"):
            pytest.fail(f"{name} is not installed, and CI is set")
        pytest.skip(f"{name} is not installed")
    return found


def run(*argv, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(argv, capture_output=True, text=True, timeout=120, **kwargs)


def compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


def defaults(value):
    """A compose value with every ``${NAME:-default}`` replaced by its default."""
    if isinstance(value, str):
        return _VARIABLE.sub(lambda m: m.group(2) or "", value)
    if isinstance(value, dict):
        return {k: defaults(v) for k, v in value.items()}
    if isinstance(value, list):
        return [defaults(v) for v in value]
    return value


# --- Dockerfile ---------------------------------------------------------------------------------


def test_dockerfile_passes_hadolint_at_warning_level():
    result = run(tool("hadolint"), "--failure-threshold", "warning", str(DOCKERFILE))
    assert result.returncode == 0, result.stdout + result.stderr


def test_hadolint_does_fail_a_bad_dockerfile(tmp_path):
    bad = tmp_path / "Dockerfile"
    bad.write_text("FROM python:latest\nRUN apt-get install curl\n")
    result = run(tool("hadolint"), "--failure-threshold", "warning", str(bad))
    assert result.returncode != 0 and "DL3007" in result.stdout


def test_dockerfile_runs_the_readme_command_as_a_non_root_user_with_a_health_check():
    text = DOCKERFILE.read_text()
    cmd = re.findall(r"^CMD (\[.*\])$", text, re.M)
    assert cmd and yaml.safe_load(cmd[-1]) == START
    assert " ".join(START[:3]) in (ROOT / "README.md").read_text()
    user = re.findall(r"^USER (\S+)$", text, re.M)
    assert user and user[-1] not in ("root", "0")
    assert re.search(r"^HEALTHCHECK .*\n?.*/healthz", text, re.M)
    assert re.search(r"^FROM python:[\d.]+-slim", text, re.M)


def test_dockerignore_lets_in_only_what_the_image_copies():
    ignore = (ROOT / ".dockerignore").read_text().splitlines()
    allowed = {line[1:].removesuffix("/**") for line in ignore if line.startswith("!")}
    copied = set()
    for line in DOCKERFILE.read_text().splitlines():
        if line.startswith("COPY ") and "--from" not in line:
            copied.update(line.split()[1:-1])
    assert copied and copied <= allowed, copied - allowed


# --- docker-compose.yml ------------------------------------------------------------------------


def test_compose_file_validates_against_the_compose_specification():
    result = run(tool("check-jsonschema"), "--builtin-schema", "vendor.compose-spec", str(COMPOSE))
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_compose_schema_does_reject_a_broken_file(tmp_path):
    broken = compose()
    broken["services"]["api"]["deploy"]["replicas"] = [3]
    broken["services"]["api"]["healthz"] = True
    path = tmp_path / "docker-compose.yml"
    path.write_text(yaml.safe_dump(broken))
    result = run(tool("check-jsonschema"), "--builtin-schema", "vendor.compose-spec", str(path))
    assert result.returncode != 0


def test_compose_has_replicas_behind_nginx_redis_and_a_dask_cluster_with_checks_and_limits():
    services = defaults(compose()["services"])
    assert {"nginx", "api", "redis", "scheduler", "worker"} <= set(services)
    assert int(services["api"]["deploy"]["replicas"]) >= 2
    assert int(services["worker"]["deploy"]["replicas"]) >= 2
    assert services["api"]["command"] == START
    for name, service in services.items():
        assert "healthcheck" in service, f"{name} has no health check"
        limits = service["deploy"]["resources"]["limits"]
        assert limits.get("cpus") and limits.get("memory"), f"{name} has no resource limits"
    mount = services["nginx"]["volumes"][0].split(":")
    assert (ROOT / mount[0]).resolve() == NGINX_CONF and mount[1] == "/etc/nginx/nginx.conf"
    assert "server api:8000" in NGINX_CONF.read_text()


def test_every_setting_is_in_the_compose_file_and_its_values_are_valid(monkeypatch):
    env = defaults(compose()["services"]["api"]["environment"])
    documented = {key.removeprefix("SDF_").lower() for key in env}
    assert documented == set(Settings.model_fields), documented ^ set(Settings.model_fields)
    for key, value in env.items():
        monkeypatch.setenv(key, str(value))
    settings = Settings()
    services = compose()["services"]
    assert settings.redis_url.split("//")[1].split(":")[0] in services
    assert settings.dask_scheduler.split("//")[1].split(":")[0] in services
    assert settings.api_key is None and settings.cors_origins == []
    assert settings.max_resolution >= settings.dask_min_resolution, "the cluster would never be used"
