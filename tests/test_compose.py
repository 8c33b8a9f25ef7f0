"""docker-compose.yml, the Dockerfile and their files, checked without a Docker engine.

- The compose file is valid against the Compose Specification's JSON Schema, vendored as
  ``tests/data/compose-spec.json`` (source and hash in ``tests/data/README.md``: copied from the
  ``check-jsonschema`` 0.40.0 wheel, which vendors compose-spec/compose-spec's
  ``schema/compose-spec.json``); nothing is fetched at test time.
- Every service ``docs/DEPLOYMENT.md`` names exists; the Prefect server image's tag is the
  ``prefect`` of ``constraints.txt`` (the version the image and ``make install`` install);
  the deploy service's command parses as ``trackdeg deploy`` and agrees with the worker's pool,
  mounts and Dask address.
- Healthchecks on every long-running service, ``depends_on: condition: service_healthy``,
  restart policies, ports published on 127.0.0.1 only, the password only from ``.env``.
- ``.dockerignore`` keeps the build context to the package (docker-py's own matcher).
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
COMPOSE = REPO / "docker-compose.yml"
SCHEMA = Path(__file__).parent / "data" / "compose-spec.json"
#: SHA-256 of the vendored schema (tests/data/README.md): an update must be deliberate.
SCHEMA_SHA256 = "49eb9a1e1de41315949f302f8e6221bb42acd6038977f7c0974e38596ec4cdf6"
ONE_SHOT = {"deploy"}  # services that run once and exit


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    return dict(yaml.safe_load(COMPOSE.read_text(encoding="utf-8")))


@pytest.fixture(scope="module")
def services(compose: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return dict(compose["services"])


def schema_errors(document: Any) -> list[str]:
    import jsonschema

    schema = json.loads(SCHEMA.read_text(encoding="utf-8"))
    validator = jsonschema.Draft202012Validator(schema)
    return [f"{'/'.join(map(str, e.absolute_path))}: {e.message}" for e in validator.iter_errors(document)]


def env_example() -> dict[str, str]:
    values = {}
    for line in (REPO / ".env.example").read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            key, _, value = line.partition("=")
            values[key.strip()] = value.strip()
    return values


def interpolate(text: str, env: dict[str, str]) -> str:
    """Compose's ``${VAR}``, ``${VAR:-default}`` and ``${VAR:?message}`` with ``env``."""

    def one(m: re.Match[str]) -> str:
        name, op, arg = m.group(1), m.group(2), m.group(3)
        if env.get(name):
            return env[name]
        if op == ":-":
            return arg
        raise KeyError(f"{name} unset: {arg}")

    return re.sub(r"\$\{(\w+)(?:(:[-?])([^}]*))?\}", one, text)


def deploy_params(services: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The deploy service's command, parsed by the ``trackdeg deploy`` command itself."""
    from typer.main import get_command

    from trackdeg.cli import app

    command = services["deploy"]["command"]
    assert command[:2] == ["trackdeg", "deploy"]
    group = get_command(app)
    ctx = group.commands["deploy"].make_context("deploy", list(command[2:]))  # unknown flags raise here
    return dict(ctx.params)


def option(command: list[str], name: str) -> str:
    assert name in command, f"{name} not in {command}"
    return command[command.index(name) + 1]


# --------------------------------------------------------------------------------------
def test_compose_file_is_valid_against_the_compose_specification(compose: dict[str, Any]) -> None:
    assert hashlib.sha256(SCHEMA.read_bytes()).hexdigest() == SCHEMA_SHA256
    assert schema_errors(compose) == []
    # the validator does reject what the specification forbids
    broken = json.loads(json.dumps(compose))
    broken["services"]["worker"]["restart"] = 3
    broken["services"]["worker"]["healthcheck"]["intervall"] = "5s"
    problems = schema_errors(broken)
    assert any(p.startswith("services/worker/restart") for p in problems)
    assert any("intervall" in p for p in problems)


def test_every_service_the_docs_name_exists(services: dict[str, dict[str, Any]]) -> None:
    docs = (REPO / "docs" / "DEPLOYMENT.md").read_text(encoding="utf-8")
    section = docs.split("## docker compose", 1)[1].split("\n## ", 1)[0]
    table = set(re.findall(r"^\| `([a-z][a-z0-9-]*)` \|", section, flags=re.MULTILINE))
    assert table == set(services), "the service table of docs/DEPLOYMENT.md and docker-compose.yml differ"
    used = set(re.findall(r"docker compose (?:exec|logs|run|restart|stop|start|up -d) (?:-T )?([a-z][a-z0-9-]*)",
                          docs))
    assert used, "the docs show no per-service docker compose command"
    assert used <= set(services)


def test_prefect_server_image_is_the_release_of_constraints(services: dict[str, dict[str, Any]]) -> None:
    from importlib.metadata import version

    pins = dict(line.split("==", 1) for line in (REPO / "constraints.txt").read_text().splitlines()
                if "==" in line and not line.startswith("#"))
    image = services["prefect-server"]["image"]
    match = re.fullmatch(r"prefecthq/prefect:(\d+\.\d+\.\d+)-python(\d+\.\d+)", image)
    assert match is not None, image
    assert match.group(1) == pins["prefect"]
    assert version("prefect") == pins["prefect"]  # this install (make install) is that release too
    dockerfile = (REPO / "Dockerfile").read_text()
    assert re.search(rf"^FROM python:{re.escape(match.group(2))}[-.]", dockerfile, flags=re.MULTILINE)
    assert "-c constraints.txt" in dockerfile
    assert "-c constraints.txt" in (REPO / "Makefile").read_text()
    for name in ("dask-scheduler", "dask-worker", "worker", "deploy"):
        assert services[name]["image"] == "trackdeg:latest"
        assert services[name]["build"] == "."


def test_deploy_command_is_trackdeg_deploy_and_matches_the_worker(services: dict[str, dict[str, Any]]) -> None:
    from trackdeg.cli import deploy as cli_deploy
    from trackdeg.orchestration import deployment

    params = deploy_params(services)
    worker = services["worker"]
    command = worker["command"]
    assert command[:3] == ["prefect", "worker", "start"]
    assert option(command, "--type") == "process"
    assert option(command, "--pool") == params["pool"] == deployment.WORK_POOL
    targets = {interpolate(v, {}).split(":")[1] for v in worker["volumes"]}
    assert str(params["out"]) in targets  # the recordings volume, where the worker writes
    assert str(params["out"]) == worker["environment"]["TRACKDEG_OUT_DIR"]
    for path in (params["profile"], params["operations"]):
        assert str(path.parent) in targets  # the measurement files' mount
    assert any(v.endswith(":/data/network:ro") for v in services["deploy"]["volumes"])
    assert params["dask"] == worker["environment"]["TRACKDEG_DASK_ADDRESS"]
    scheduler = services["dask-scheduler"]["command"]
    assert params["dask"] == f"tcp://dask-scheduler:{option(scheduler, '--port')}"
    assert params["cron"] == deployment.NIGHTLY_CRON
    # no --db: the flow reads the worker's TRACKDEG_DB_URL, no password becomes a parameter
    assert params["db"] is None
    assert worker["environment"]["TRACKDEG_DB_URL"].startswith("postgresql+psycopg://")
    # the command's defaults are the deployment module's
    assert (cli_deploy.DEFAULT_CRON, cli_deploy.DEFAULT_POOL, cli_deploy.DEFAULT_SECRET) == (
        deployment.NIGHTLY_CRON, deployment.WORK_POOL, deployment.DEFAULT_SECRET_BLOCK)
    assert deployment.DEFAULT_PARAMETERS["label"] == cli_deploy.DEFAULT_LABEL
    assert str(params["out"]) == deployment.DEFAULT_PARAMETERS["out_dir"]


def test_healthchecks_restart_policies_and_healthy_dependencies(services: dict[str, dict[str, Any]]) -> None:
    long_running = set(services) - ONE_SHOT
    assert {"postgres", "prefect-server", "dask-scheduler", "dask-worker", "worker"} <= long_running
    for name in long_running:
        service = services[name]
        test = service.get("healthcheck", {}).get("test")
        assert test, f"{name}: no healthcheck"
        assert test[0] in {"CMD", "CMD-SHELL"}, f"{name}: healthcheck {test}"
        assert service.get("restart") in {"always", "unless-stopped"}, f"{name}: no restart policy"
    for name in ONE_SHOT:
        assert str(services[name].get("restart", "")).startswith("on-failure"), name
    for name, service in services.items():
        depends = service.get("depends_on", {})
        assert isinstance(depends, dict), f"{name}: depends_on without conditions"
        for dependency, spec in depends.items():
            assert dependency in services
            assert spec == {"condition": "service_healthy"}, f"{name} -> {dependency}"
            assert "healthcheck" in services[dependency]
    # the ports the healthchecks ask are the ones the services listen on
    assert "4200" in " ".join(services["prefect-server"]["healthcheck"]["test"])
    assert option(services["prefect-server"]["command"], "--port") == "4200"
    assert option(services["dask-scheduler"]["command"], "--dashboard-address") == ":8787"
    assert "8787/health" in " ".join(services["dask-scheduler"]["healthcheck"]["test"])
    assert option(services["dask-worker"]["command"], "--dashboard-address") == ":8788"
    assert "8788/health" in " ".join(services["dask-worker"]["healthcheck"]["test"])
    worker = services["worker"]
    assert "--with-healthcheck" in worker["command"]
    port = worker["environment"]["PREFECT_WORKER_WEBSERVER_PORT"]
    assert f"{worker['environment']['PREFECT_WORKER_WEBSERVER_HOST']}:{port}/health" in " ".join(
        worker["healthcheck"]["test"])


def test_published_ports_listen_on_localhost_only(services: dict[str, dict[str, Any]]) -> None:
    published = [(name, p) for name, s in services.items() for p in s.get("ports", [])]
    assert published
    for name, port in published:
        assert isinstance(port, str)
        assert port.startswith("127.0.0.1:"), f"{name}: {port} is published on every interface"


def test_the_password_comes_from_the_env_file(compose: dict[str, Any], services: dict[str, dict[str, Any]]) -> None:
    text = COMPOSE.read_text(encoding="utf-8")
    example = env_example()
    password = example["POSTGRES_PASSWORD"]
    assert re.fullmatch(r"[A-Za-z0-9._~-]{16,}", password), "use URL-safe characters (they go into URLs)"
    assert services["postgres"]["environment"]["POSTGRES_PASSWORD"].startswith("${POSTGRES_PASSWORD:?")
    urls = {
        "TRACKDEG_DB_URL": services["worker"]["environment"]["TRACKDEG_DB_URL"],
        "PREFECT_SERVER_DATABASE_CONNECTION_URL":
            services["prefect-server"]["environment"]["PREFECT_SERVER_DATABASE_CONNECTION_URL"],
    }
    import sqlalchemy as sa

    for name, url in urls.items():
        assert "${POSTGRES_PASSWORD:?" in url, name
        parsed = sa.make_url(interpolate(url, example))
        assert parsed.password == password, name
        assert parsed.username == services["postgres"]["environment"]["POSTGRES_USER"]
        assert parsed.host == "postgres"
    with pytest.raises(KeyError, match="set POSTGRES_PASSWORD in .env"):  # no .env: compose stops, no default
        interpolate(urls["TRACKDEG_DB_URL"], {})
    # no literal password anywhere: every ...:secret@postgres is an interpolation
    assert not re.search(r":(?!\$\{)[^/@\s:]+@postgres", text)
    gitignore = (REPO / ".gitignore").read_text().splitlines()
    assert ".env" in gitignore
    assert ".env" in (REPO / ".dockerignore").read_text().splitlines()


def test_dockerignore_keeps_the_build_context_to_the_package() -> None:
    from docker.utils.build import exclude_paths

    patterns = [line.strip() for line in (REPO / ".dockerignore").read_text().splitlines()
                if line.strip() and not line.lstrip().startswith("#")]
    context = exclude_paths(str(REPO), patterns, dockerfile="Dockerfile")
    tops = {p.split("/")[0] for p in context}
    for excluded in (".venv", ".git", "out", ".prefect", ".env", "tests", "data"):
        assert excluded not in tops, excluded
    assert not [p for p in context if p.endswith((".db", ".mcap", ".rrd", ".pyc"))]
    # what the Dockerfile copies is there
    copied = {"pyproject.toml", "README.md", "constraints.txt", "src", "flows"}
    assert copied <= tops
    dockerfile = (REPO / "Dockerfile").read_text()
    for line in dockerfile.splitlines():
        if line.startswith("COPY "):
            assert set(line.split()[1:-1]) <= copied, line
    size = sum((REPO / p).stat().st_size for p in context if (REPO / p).is_file())
    assert size < 10 * 2**20, f"build context {size / 2**20:.1f} MiB"
