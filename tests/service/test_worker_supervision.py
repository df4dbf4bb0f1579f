"""The embedded worker is supervised, and any live process reclaims expired leases (issue 13, item 1)."""
from __future__ import annotations

import logging
import os
import re
import signal
import time

import httpx
import pytest
from fastapi.testclient import TestClient

from kinematics import SEED_NAME, WENGER_CHABLAT
from octree_store.analysis import analysis_key
from octree_store.store import make_engine
from service.app import create_app
from service.jobs import JobQueue

SEED_DEPTH = 5  # the depth of the tests' settings (tests/service/conftest.py)


@pytest.mark.slow
def test_a_killed_embedded_worker_is_restarted_and_its_build_completes(database_url, make_settings, serve,
                                                                       helpers, caplog):
    # The server registers the seed at start-up and its embedded worker builds it.
    settings = make_settings(database_url, embedded_worker=True, lease_seconds=3.0, heartbeat_seconds=0.2)
    app = create_app(settings)
    key = analysis_key(WENGER_CHABLAT, SEED_DEPTH)
    queue = app.state.registry.queue
    caplog.set_level(logging.WARNING, logger="service.jobs")
    with serve(app) as server:
        supervised = app.state.embedded_worker
        helpers.wait_for(lambda: (job := queue.get(key)).status == "running" and job.progress > 0, 120,
                         "the build to start")
        killed_pid, killed_owner = supervised.pid, supervised.owner
        assert queue.get(key).lease_owner == killed_owner
        os.kill(killed_pid, signal.SIGKILL)
        started = time.monotonic()
        # Within a lease and a build (2 minutes is ample for depth 5 on a loaded machine).
        job = helpers.wait_for(lambda: (job := queue.get(key)).status == "ready" and job, settings.lease_seconds + 120,
                               "the job to be ready again")
        assert time.monotonic() - started < settings.lease_seconds + 120
        # The same server, its one supervised child: no second worker was started by hand.
        assert supervised.restarts == 1
        assert supervised.last_exit_code == -signal.SIGKILL
        assert supervised.pid != killed_pid and supervised.alive
        assert job.attempts == 2 and job.built_by == supervised.owner
        ready = httpx.get(f"{server.url}/readyz").json()
        assert ready["status"] == "ready"
        assert [w["owner"] for w in ready["workers"]] == [supervised.owner]
        assert ready["embedded_worker"]["restarts"] == 1
    assert any("died with exit code -9" in record.getMessage() for record in caplog.records)


def test_the_api_reclaims_an_expired_lease_and_reports_no_live_worker(sqlite_url, make_settings, helpers):
    settings = make_settings(sqlite_url, lease_seconds=1.0, heartbeat_seconds=0.1)
    engine = make_engine(sqlite_url)
    queue = JobQueue(engine, lease_seconds=settings.lease_seconds)
    app = create_app(settings)
    key = analysis_key(WENGER_CHABLAT, SEED_DEPTH)
    # A worker claimed the seed, announced itself, then died without a word.
    assert queue.claim("dead-host:1:cafe").id == key
    queue.beat("dead-host:1:cafe", time.time())
    with TestClient(app) as api:  # the lifespan runs the janitor; no worker runs
        assert api.get(f"/v1/manipulators/{SEED_NAME}").json()["status"] == "running"
        helpers.wait_for(lambda: queue.get(key).status == "queued", 10, "the API to reclaim the lease")
        job = queue.get(key)
        assert job.lease_owner is None and job.attempts == 1
        ready = api.get("/readyz").json()
        assert ready["status"] == "degraded" and ready["workers"] == [] and ready["embedded_worker"] is None
    engine.dispose()


def test_a_job_whose_workers_keep_dying_fails_after_max_attempts(sqlite_url):
    engine = make_engine(sqlite_url)
    queue = JobQueue(engine, lease_seconds=60.0, max_attempts=2)
    queue.submit("job", WENGER_CHABLAT.to_dict(), SEED_DEPTH)
    for attempt in (1, 2):
        assert queue.claim(f"worker-{attempt}").attempts == attempt
        queue.expire_owner(f"worker-{attempt}")
    job = queue.get("job")
    assert job.status == "failed" and "abandoned after 2 attempts" in job.error
    engine.dispose()


@pytest.mark.slow
def test_restarts_back_off_and_are_logged(sqlite_url, make_settings, helpers, caplog):
    from service.jobs import EmbeddedWorker

    caplog.set_level(logging.WARNING, logger="service.jobs")
    supervised = EmbeddedWorker(make_settings(sqlite_url), min_backoff=0.2, max_backoff=0.4).start()
    try:
        for restart in (1, 2, 3):
            pid = helpers.wait_for(lambda: supervised.alive and supervised.pid, 60, "a live child")
            os.kill(pid, signal.SIGKILL)
            helpers.wait_for(lambda restart=restart: supervised.restarts == restart, 60, f"restart {restart}")
    finally:
        supervised.stop()
    delays = [float(m.group(1)) for record in caplog.records
              if (m := re.search(r"restarting it in ([0-9.]+) s", record.getMessage()))]
    assert delays == [0.2, 0.4, 0.4]  # doubling, up to the maximum
    assert not supervised.alive
