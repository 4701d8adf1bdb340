"""docker-compose.yml agrees with the code: the services' environment names only `Settings`
fields (or the worker's own variables) with values `Settings` accepts, the store URL points at
the postgres service's user, database and password, and the volumes, health checks, ports and
start order fit together."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import yaml
from sqlalchemy.engine import make_url

from server.settings import Settings
from storage import db

COMPOSE = Path(__file__).resolve().parents[2] / "docker-compose.yml"
WORKER_ONLY = {"MUJOCO_GL"}  # read by the trainer's renderer, not a server setting


def _filled(value: str) -> str:
    """The value with every ${NAME...} replaced by a stand-in: `<NAME>`."""
    return re.sub(r"\$\{(\w+)[^}]*\}", lambda m: f"x{m.group(1).lower()}x", value)


def _option(command: list[str], name: str) -> str:
    return command[command.index(name) + 1]


def test_the_compose_file_agrees_with_the_settings():
    spec = yaml.safe_load(COMPOSE.read_text())
    services = spec["services"]
    assert set(services) == {"postgres", "server", "trainer"}
    fields = {f"PAWS_{name.upper()}" for name in Settings.model_fields}

    pg = services["postgres"]
    pg_env = pg["environment"]
    for name in ("server", "trainer"):
        env = services[name]["environment"]
        unknown = {k for k in env if k not in fields and k not in WORKER_ONLY}
        assert unknown == set(), f"{name}: {unknown} are no Settings field"
        settings = Settings(**{k.removeprefix("PAWS_").lower(): _filled(v) for k, v in env.items() if k in fields})
        url = make_url(db.database_url(settings.database_url))
        assert url.get_backend_name() == "postgresql" and url.drivername == "postgresql+psycopg"
        assert (url.host, url.port, url.database, url.username) == ("postgres", 5432, pg_env["POSTGRES_DB"],
                                                                    pg_env["POSTGRES_USER"])
        assert url.password == _filled(pg_env["POSTGRES_PASSWORD"])
        assert str(settings.data_dir) == "/data"
        assert "paws-data:/data" in services[name]["volumes"]
        assert services[name]["depends_on"]["postgres"]["condition"] == "service_healthy"
    assert services["trainer"]["depends_on"]["server"]["condition"] == "service_healthy"
    assert services["server"]["environment"]["PAWS_DATABASE_URL"] == services["trainer"]["environment"]["PAWS_DATABASE_URL"]

    # the volumes the services mount are declared; PostgreSQL keeps its data on one of them
    mounted = {v.split(":")[0] for s in services.values() for v in s.get("volumes", [])}
    assert mounted == set(spec["volumes"]) == {"paws-data", "paws-db"}
    assert "paws-db:/var/lib/postgresql/data" in pg["volumes"]

    # postgres's health check asks for its own user and database; the server's for its own port
    check = pg["healthcheck"]["test"]
    assert check[:2] == ["CMD", "pg_isready"]
    assert _option(check, "--username") == pg_env["POSTGRES_USER"] and _option(check, "--dbname") == pg_env["POSTGRES_DB"]
    server = services["server"]
    command = server["command"]
    assert command[:2] == ["paws", "serve"] and int(_option(command, "--workers")) >= 2
    port = int(_option(command, "--port"))
    Settings(host=_option(command, "--host"), port=port)
    assert f"http://127.0.0.1:{port}/api/health" in " ".join(server["healthcheck"]["test"])
    assert any(p.rsplit(":", 1)[1] == str(port) and p.startswith("127.0.0.1:") for p in server["ports"])
    assert shlex.join(services["trainer"]["command"]) == "paws worker"
    # PostgreSQL takes the connections every server process may pool, and the worker's
    pooled = db._create(make_url(db.database_url("postgresql+psycopg://x@h/d"))).pool
    per_process = pooled.size() + pooled._max_overflow  # type: ignore[attr-defined]
    max_connections = int(_option(pg["command"], "-c").removeprefix("max_connections="))
    assert max_connections >= per_process * (int(_option(command, "--workers")) + 1)
