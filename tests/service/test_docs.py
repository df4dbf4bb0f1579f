"""/docs and /redoc work offline: every asset is served locally."""
from __future__ import annotations

import re
import shutil
import subprocess
from urllib.parse import urlparse

import pytest
from fastapi.testclient import TestClient

from service.app import STATIC_DIR, create_app

OPERATIONS = {
    "inverse_kinematics": "/v1/kinematics/inverse", "forward_kinematics": "/v1/kinematics/forward",
    "joint_slice": "/v1/kinematics/joint-slice",
    "create_manipulator": "/v1/manipulators", "list_manipulators": "/v1/manipulators",
    "get_manipulator": "/v1/manipulators/{ref}", "classify_poses": "/v1/manipulators/{ref}/classify",
    "compare_designs": "/v1/designs/compare", "health": "/healthz", "readiness": "/readyz",
}


@pytest.fixture
def http(sqlite_url, make_settings):
    with TestClient(create_app(make_settings(sqlite_url))) as client:
        yield client


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_pages_reference_only_local_assets(http, page, html_references):
    response = http.get(page)
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/html")
    # No absolute URL at all: not in attributes, not in the inline script.
    assert re.findall(r"https?://", response.text) == []
    urls = html_references(response.text)
    assert len(urls) >= 2
    for url in urls:
        assert not urlparse(url).netloc, url
        asset = http.get(url)
        assert asset.status_code == 200 and len(asset.content) > 100, url
    assert "/openapi.json" in response.text
    assert http.get("/openapi.json").status_code == 200


def test_default_docs_urls_are_gone(http):
    spec = http.get("/openapi.json").json()
    assert "/docs" not in spec["paths"] and "/redoc" not in spec["paths"]
    assert http.get("/docs/oauth2-redirect").status_code == 404


def test_shipped_assets_are_pinned_and_licensed():
    versions = (STATIC_DIR / "VERSIONS").read_text()
    assert "swagger-ui-dist 5.36.0" in versions and "redoc 2.5.4" in versions
    for path in ("swagger-ui/LICENSE", "swagger-ui/NOTICE", "redoc/LICENSE", "swagger-ui/swagger-ui-bundle.js",
                 "swagger-ui/swagger-ui.css", "swagger-ui/favicon-32x32.png", "redoc/redoc.standalone.js"):
        assert (STATIC_DIR / path).stat().st_size > 0, path


def _render(url: str, tmp_path) -> str:
    done = subprocess.run(
        ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         f"--user-data-dir={tmp_path / 'chromium'}", "--dump-dom", "--virtual-time-budget=10000", url],
        capture_output=True, text=True, timeout=90)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


@pytest.mark.skipif(shutil.which("chromium") is None,
                    reason="Debian chromium is not installed (apt-get install -y chromium); CI installs it")
@pytest.mark.slow
def test_headless_browser_renders_every_operation(live_server, tmp_path):
    swagger = _render(f"{live_server.url}/docs", tmp_path)
    for operation_id, path in OPERATIONS.items():
        # Swagger UI gives each operation a DOM id from its tag and operationId.
        assert re.search(rf'id="operations-\w+-{operation_id}"', swagger), operation_id
        assert f'data-path="{path}"' in swagger, path
    redoc = _render(f"{live_server.url}/redoc", tmp_path)
    for operation_id in OPERATIONS:
        assert f"operation/{operation_id}" in redoc, operation_id
