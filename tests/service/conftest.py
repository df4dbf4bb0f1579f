"""Fixtures of the service tests: databases, settings, apps and a real server."""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
import uuid
from html.parser import HTMLParser

import pytest
import uvicorn
from pydantic import SecretStr

from service.settings import Settings

POSTGRES = "postgresql+psycopg://postgres@127.0.0.1:5432/test"  # as postgres_admin (tests/conftest.py)
SEED_DEPTH = 5  # the tests' default depth: a real build in seconds


@pytest.fixture
def postgres_url(postgres_admin):
    """A URL on a fresh PostgreSQL schema (via search_path), dropped afterwards.

    The schema travels in the URL, so worker subprocesses see it too.
    """
    schema = f"svc_{uuid.uuid4().hex[:12]}"
    with postgres_admin.begin() as connection:
        connection.exec_driver_sql(f"CREATE SCHEMA {schema}")
    # application_name tags every connection of the test, subprocesses included.
    yield f"{POSTGRES}?options=-csearch_path%3D{schema}&application_name={schema}"
    with postgres_admin.begin() as connection:
        # Workers of a failed test may still hold connections: end them first.
        connection.exec_driver_sql(
            f"SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE application_name = '{schema}'")
        connection.exec_driver_sql(f"DROP SCHEMA {schema} CASCADE")


@pytest.fixture
def sqlite_url(tmp_path):
    return f"sqlite:///{tmp_path / 'service.db'}"


@pytest.fixture(params=["sqlite", "postgres"])
def database_url(request):
    """Each database the service supports, for real."""
    return request.getfixturevalue(f"{request.param}_url")


def _make_settings(url: str, **overrides) -> Settings:
    # compile_ahead off: the tests' workers start by the dozen, and their kernels compile once per run anyway.
    values = dict(database_url=url, default_depth=SEED_DEPTH, lease_seconds=2.0, heartbeat_seconds=0.2,
                  poll_seconds=0.05, max_poses=1000, compile_ahead=False)
    values.update(overrides)
    return Settings(**values)


@pytest.fixture
def make_settings():
    """``make_settings(url, **overrides)``: settings with the small depth and short leases."""
    return _make_settings


def settings_environment(settings: Settings) -> dict[str, str]:
    """This process's environment plus ``settings`` as ``ASSEMBLY_MODES_*`` variables."""
    env = dict(os.environ)
    for name, value in settings.model_dump().items():
        if isinstance(value, SecretStr):
            value = value.get_secret_value()
        # An unset optional setting stays unset: "None" would be a value (a token, say).
        if value is not None and not isinstance(value, list):
            env[f"ASSEMBLY_MODES_{name.upper()}"] = str(value)
    return env


def wait_for(predicate, timeout: float, what: str):
    """Poll ``predicate`` until it returns something true, and return that."""
    deadline = time.monotonic() + timeout
    while not (result := predicate()):
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)
    return result


def start_cli(settings: Settings, *args: str, **popen) -> subprocess.Popen:
    """``assembly-modes ARGS`` in a subprocess configured by ``settings``; its stderr piped."""
    return subprocess.Popen([sys.executable, "-m", "service.cli", *args], env=settings_environment(settings),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, **popen)


@pytest.fixture
def helpers():
    """The subprocess helpers: ``settings_environment``, ``wait_for``, ``start_cli``, ``free_port``."""
    class Helpers:
        pass

    for function in (settings_environment, wait_for, start_cli, free_port):
        setattr(Helpers, function.__name__, staticmethod(function))
    return Helpers


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def free_port_number() -> int:
    return free_port()


class LiveServer:
    """uvicorn serving an app on a free loopback port, in a thread."""

    def __init__(self, app):
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=self.port,
                                                    log_level="warning", lifespan="on"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self):
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc):
        self.server.should_exit = True
        self.thread.join(10)


@pytest.fixture
def serve():
    """``with serve(app) as server:`` runs a real uvicorn server (``server.url``)."""
    return LiveServer


@pytest.fixture
def seed_stored_url(sqlite_url, seed_analysis_depth5):
    """``sqlite_url``, its database holding the seed analysis already."""
    from octree_store.store import AnalysisStore

    store = AnalysisStore(sqlite_url)
    store.save(seed_analysis_depth5)
    store.engine.dispose()
    return sqlite_url


@pytest.fixture
def ready_app(seed_stored_url):
    """An app whose seed analysis is ready, caching at most 2 figures and 2 mesh files."""
    from service.app import create_app

    return create_app(_make_settings(seed_stored_url, figure_cache_size=2))


@pytest.fixture
def api(ready_app):
    """A TestClient of ``ready_app``."""
    from fastapi.testclient import TestClient

    with TestClient(ready_app) as client:
        yield client


@pytest.fixture
def live_server(seed_stored_url):
    """A real uvicorn server whose seed analysis is already stored."""
    from service.app import create_app

    with LiveServer(create_app(_make_settings(seed_stored_url))) as server:
        yield server


class _References(HTMLParser):
    """Every src/href of a page."""

    def __init__(self):
        super().__init__()
        self.urls = []

    def handle_starttag(self, tag, attrs):
        self.urls += [value for name, value in attrs if name in ("src", "href") and value]


@pytest.fixture
def html_references():
    """``html_references(text)``: every src and href of an HTML page, in order."""
    def references(text: str) -> list[str]:
        parser = _References()
        parser.feed(text)
        return parser.urls
    return references
