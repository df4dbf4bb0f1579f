"""Real worker processes (``assembly-modes worker``) sharing one queue."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kinematics import WENGER_CHABLAT, Geometry
from octree_store.analysis import MIN_DEPTH, analysis_key
from octree_store.store import AnalysisStore, make_engine
from service.jobs import JobQueue

# Each test starts worker or server processes, which build analyses.
pytestmark = pytest.mark.slow


def test_two_workers_race_and_build_each_job_once(database_url, make_settings, helpers):
    settings = make_settings(database_url)
    engine = make_engine(database_url)
    queue = JobQueue(engine, lease_seconds=settings.lease_seconds)
    geometries = [Geometry.from_dict({"base": [[0, 0], [12, 0], [3, 9]], "platform_sides": [8, 7, 9],
                                      "rho_min": 5, "rho_max": rho_max}) for rho_max in (18, 19, 20, 21)]
    ids = []
    for geometry in geometries:
        job, _ = queue.submit(analysis_key(geometry, MIN_DEPTH), geometry.to_dict(), MIN_DEPTH)
        ids.append(job.id)
    workers = [helpers.start_cli(settings, "worker", "--exit-when-idle") for _ in range(2)]
    logs = [worker.communicate(timeout=120)[1] for worker in workers]
    assert [worker.returncode for worker in workers] == [0, 0], logs
    claimed = [re.findall(r"job ([0-9a-f]{64}) \(depth", log) for log in logs]
    # Every job was claimed by exactly one worker, once: nothing was built twice.
    assert sorted(claimed[0] + claimed[1]) == sorted(ids)
    final = [queue.get(job_id) for job_id in ids]
    assert all(job.attempts == 1 and job.status in ("ready", "failed") for job in final), final
    assert any(job.status == "ready" for job in final)
    store = AnalysisStore(engine=engine)
    assert sorted(info.key for info in store.list()) == sorted(job.id for job in final if job.status == "ready")
    engine.dispose()


def test_killed_worker_is_replaced_after_its_lease(database_url, make_settings, seed_analysis_depth5, helpers):
    settings = make_settings(database_url, lease_seconds=2.0, heartbeat_seconds=0.2)
    engine = make_engine(database_url)
    queue = JobQueue(engine, lease_seconds=settings.lease_seconds)
    store = AnalysisStore(engine=engine)
    key = analysis_key(WENGER_CHABLAT, 5)
    queue.submit(key, WENGER_CHABLAT.to_dict(), 5)

    first = helpers.start_cli(settings, "worker")
    # Mid-build: claimed, and the heartbeat has written a stage of the build.
    helpers.wait_for(lambda: (job := queue.get(key)).status == "running" and job.stage != "claimed", 60, "the build")
    first.send_signal(signal.SIGKILL)
    first.wait(10)
    assert queue.get(key).status == "running"  # nobody knows yet

    second = helpers.start_cli(settings, "worker")
    try:
        job = helpers.wait_for(lambda: (job := queue.get(key)).status == "ready" and job, 120, "the second worker")
    finally:
        second.send_signal(signal.SIGTERM)
        second.communicate(timeout=30)
    assert second.returncode == 0
    assert job.attempts == 2 and job.lease_owner is None
    # One good result in the cache, the same as a build in this process.
    (info,) = store.list()
    assert info.key == key
    loaded = store.load(key).to_arrays()
    expected = seed_analysis_depth5.to_arrays()
    assert all(np.array_equal(loaded[name], expected[name]) for name in expected)
    engine.dispose()


def _owner(worker: subprocess.Popen) -> str:
    """The owner identity a worker announces when it starts (its first log line naming it)."""
    while line := worker.stderr.readline():
        if found := re.search(r"worker (\S+) on ", line):
            return found.group(1)
    raise AssertionError(f"worker {worker.pid} exited without announcing itself")


def test_a_sweep_spreads_across_two_workers(postgres_url, make_settings, helpers):
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.client import Client
    from service.schemas import SEED_GEOMETRY

    settings = make_settings(postgres_url)
    workers = [helpers.start_cli(settings, "worker") for _ in range(2)]
    try:
        # Both workers poll the queue before the sweep arrives, so either may claim any job.
        owners = [_owner(worker) for worker in workers]
        with TestClient(create_app(settings)) as http, Client(http_client=http) as api:
            table = api.compare(base=SEED_GEOMETRY, depth=5, timeout=300, poll_interval=0.2,
                                sweep=[{"parameter": "rho_max", "values": [29, 31, 33, 35]}])
            jobs = [http.app.state.registry.queue.get(row.id) for row in table.designs]
    finally:
        for worker in workers:
            worker.send_signal(signal.SIGTERM)
        logs = [worker.communicate(timeout=30)[1] for worker in workers]
    assert [worker.returncode for worker in workers] == [0, 0], logs
    assert table.status == "complete" and [row.status for row in table.designs] == ["ready"] * 4
    # Both workers took part, and each job was built once (one claim each).
    built_by = [job.built_by for job in jobs]
    assert set(built_by) == set(owners), built_by
    assert all(job.attempts == 1 for job in jobs)


def _children(pid: int) -> set[int]:
    found = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        found |= {int(child) for child in (task / "children").read_text().split()}
    return found


@pytest.mark.parametrize("ctrl_c", [False, True], ids=["sigterm", "ctrl-c"])
def test_serve_builds_in_an_embedded_worker_without_blocking(sqlite_url, make_settings, free_port_number,
                                                             helpers, ctrl_c):
    from service.client import Client

    environment = helpers.settings_environment(make_settings(sqlite_url))
    del environment["ASSEMBLY_MODES_EMBEDDED_WORKER"]  # serve's own default: a worker
    server = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--port", str(free_port_number),
                               "--log-level", "warning"], env=environment,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                              start_new_session=True)
    try:
        with Client(f"http://127.0.0.1:{free_port_number}", retries=8, backoff=0.25, timeout=10) as api:
            api.health()  # retried until the server listens
            worker_pids = _children(server.pid)
            assert worker_pids, "serve started no worker process"
            answered_while_building = set()

            def probe(manipulator):
                api.health()
                if manipulator.status == "running" and 0 < manipulator.progress < 1:
                    answered_while_building.add(manipulator.progress)

            seed = api.wait_until_ready("wenger-chablat", timeout=120, poll_interval=0.1, on_progress=probe)
            assert seed.status == "ready" and seed.summary is not None
            # The build ran in another process: the API answered polls and health checks at several stages
            # of it (a build that blocked the API would let no request through between its start and its end).
            assert len(answered_while_building) >= 3, answered_while_building
    finally:
        if ctrl_c:
            # A terminal's Ctrl-C reaches every process of the foreground group, the worker too.
            os.killpg(server.pid, signal.SIGINT)
        else:
            server.send_signal(signal.SIGTERM)
        _, log = server.communicate(timeout=30)
    # uvicorn shuts down gracefully, then re-raises SIGTERM on itself.
    assert server.returncode in (0, -signal.SIGTERM), log
    assert "Traceback" not in log
    # Nothing is left for multiprocessing's resource tracker to warn of, even when SIGTERM ends the process.
    assert "leaked semaphore" not in log, log
    # The worker (and multiprocessing's helper) exit with the server.
    helpers.wait_for(lambda: not any(Path(f"/proc/{pid}").exists() for pid in worker_pids), 10, "the worker to exit")


def _listening_pids(pid: int, port: int) -> set[int]:
    """``pid`` and its descendants that hold the socket listening on ``port``."""
    inodes = {line.split()[9] for line in Path("/proc/net/tcp").read_text().splitlines()[1:]
              if line.split()[1].endswith(f":{port:04X}") and line.split()[3] == "0A"}
    found, todo = set(), [pid]
    while todo:
        current = todo.pop()
        todo += _children(current)
        links = {os.readlink(fd) for fd in Path(f"/proc/{current}/fd").iterdir()}
        if any(f"socket:[{inode}]" in links for inode in inodes):
            found.add(current)
    return found


def test_serve_runs_several_api_processes_and_one_embedded_worker(seed_stored_url, make_settings, free_port_number,
                                                                 helpers):
    from service.client import Client

    environment = helpers.settings_environment(make_settings(seed_stored_url))
    del environment["ASSEMBLY_MODES_EMBEDDED_WORKER"]
    server = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--port", str(free_port_number),
                               "--workers", "2", "--log-level", "warning"], env=environment,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        with Client(f"http://127.0.0.1:{free_port_number}", retries=8, backoff=0.25, timeout=30) as api:
            api.health()
            # serve supervises the API processes on the port; they hold its socket, not the worker.
            helpers.wait_for(lambda: len(_listening_pids(server.pid, free_port_number) - {server.pid}) == 2, 30,
                             "two API processes")
            api_pids = _listening_pids(server.pid, free_port_number) - {server.pid}
            assert len(api_pids) == 2
            # Plans answered, whichever process takes them; one embedded worker announces itself.
            for start, goal in ([[-8.73, 12.18, -0.99], [1.5, 16.0, -0.5]], [[1.5, 16.0, -0.5], [-8.73, 12.18, -0.99]]):
                assert api.plan("wenger-chablat", start, goal).case in (0, 1, 2, 3)
            workers = helpers.wait_for(lambda: api.readiness().workers, 30, "the embedded worker's heartbeat")
            assert len(workers) == 1 and workers[0].owner.endswith(":embedded")
    finally:
        server.send_signal(signal.SIGTERM)
        _, log = server.communicate(timeout=60)
    assert "Traceback" not in log
    assert not any(Path(f"/proc/{pid}").exists() for pid in api_pids)
