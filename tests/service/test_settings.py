"""Settings from ASSEMBLY_MODES_* environment variables."""
from __future__ import annotations

import pytest
from pydantic import ValidationError

from octree_store import analysis
from service.settings import Settings


def test_defaults(monkeypatch):
    for name in list(Settings.model_fields):
        monkeypatch.delenv(f"ASSEMBLY_MODES_{name.upper()}", raising=False)
    settings = Settings()
    assert settings.database_url == "sqlite:///./assembly_modes.db"
    assert settings.default_depth == analysis.DEFAULT_DEPTH and settings.max_depth == analysis.MAX_DEPTH
    assert settings.cors_origins == [] and settings.embedded_worker is False


def test_environment(monkeypatch):
    monkeypatch.setenv("ASSEMBLY_MODES_DATABASE_URL", "postgresql+psycopg://db/x")
    monkeypatch.setenv("ASSEMBLY_MODES_CORS_ORIGINS", "http://a.example, http://b.example")
    monkeypatch.setenv("ASSEMBLY_MODES_EMBEDDED_WORKER", "true")
    monkeypatch.setenv("ASSEMBLY_MODES_MAX_POSES", "12")
    settings = Settings()
    assert settings.database_url == "postgresql+psycopg://db/x"
    assert settings.cors_origins == ["http://a.example", "http://b.example"]
    assert settings.embedded_worker is True and settings.max_poses == 12


@pytest.mark.parametrize("values", [
    {"default_depth": analysis.MAX_DEPTH, "max_depth": analysis.MIN_DEPTH},
    {"default_depth": analysis.MAX_DEPTH + 1},
    {"lease_seconds": 5, "heartbeat_seconds": 5},
    {"max_poses": 0},
])
def test_inconsistent_settings_are_refused(values):
    with pytest.raises(ValidationError):
        Settings(**values)


def test_cors_is_off_unless_configured(sqlite_url, make_settings):
    from fastapi.testclient import TestClient

    from service.app import create_app

    preflight = {"Origin": "http://a.example", "Access-Control-Request-Method": "POST"}
    with TestClient(create_app(make_settings(sqlite_url))) as api:
        assert "access-control-allow-origin" not in api.options("/v1/kinematics/inverse", headers=preflight).headers
        # A simple cross-origin request is answered, but no browser may read it.
        simple = api.get("/healthz", headers={"Origin": "http://a.example"})
        assert simple.status_code == 200 and "access-control-allow-origin" not in simple.headers
    with TestClient(create_app(make_settings(sqlite_url, cors_origins=["http://a.example"]))) as api:
        answer = api.options("/v1/kinematics/inverse", headers=preflight)
        assert answer.headers["access-control-allow-origin"] == "http://a.example"
        other = api.get("/healthz", headers={"Origin": "http://b.example"})
        assert "access-control-allow-origin" not in other.headers
