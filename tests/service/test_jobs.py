"""Queue mechanics on both databases, in process.

The builders here are stand-ins that sleep or raise (and return the real
seed analysis): they exercise claims, leases and failures, not the analysis.
"""
from __future__ import annotations

import threading
import time

import pytest
import sqlalchemy as sa

from kinematics import WENGER_CHABLAT
from octree_store.store import AnalysisStore, make_engine
from service.jobs import JobQueue, NameTaken, Worker, jobs


@pytest.fixture
def backend(database_url):
    engine = make_engine(database_url)
    queue = JobQueue(engine, lease_seconds=1.0, max_attempts=2)
    store = AnalysisStore(engine=engine)
    yield queue, store
    engine.dispose()


def _submit_seed(queue, analysis, **kwargs):
    job, created = queue.submit(analysis.key, WENGER_CHABLAT.to_dict(), analysis.depth, **kwargs)
    return job


def _sleeper(analysis, seconds=0.6, steps=6, calls=None):
    def build(geometry, depth, progress):
        if calls is not None:
            calls.append(depth)
        for step in range(steps):
            progress(step / steps, f"step {step}")
            time.sleep(seconds / steps)
        return analysis
    return build


def _building(queue, key, target):
    """Run ``target`` in a thread and return once it has claimed ``key``."""
    runner = threading.Thread(target=target)
    runner.start()
    while queue.get(key).status != "running":
        time.sleep(0.01)
    return runner


def _worker(queue, store, builder, **kwargs):
    return Worker(queue, store, builder=builder, heartbeat_seconds=0.1, poll_seconds=0.02, **kwargs)


def test_submit_is_idempotent_and_names_are_unique(backend, seed_analysis_depth5):
    queue, _ = backend
    job, created = queue.submit("a" * 64, WENGER_CHABLAT.to_dict(), 5, name="one")
    assert created and job.status == "queued" and job.attempts == 0
    again, created = queue.submit("a" * 64, WENGER_CHABLAT.to_dict(), 5, name="one")
    assert not created and again.id == job.id
    with pytest.raises(NameTaken):
        queue.submit("b" * 64, WENGER_CHABLAT.to_dict(), 6, name="one")
    assert queue.get("b" * 64) is None
    assert queue.find("one").id == "a" * 64
    queue.submit("b" * 64, WENGER_CHABLAT.to_dict(), 6)
    queue.set_name("b" * 64, "one", take_over=True)
    assert queue.find("one").id == "b" * 64 and queue.get("a" * 64).name is None
    assert queue.counts() == {"queued": 2, "running": 0, "ready": 0, "failed": 0}


def test_concurrent_claims_take_each_job_once(backend):
    queue, _ = backend
    ids = [f"{i:064x}" for i in range(6)]
    for job_id in ids:
        queue.submit(job_id, WENGER_CHABLAT.to_dict(), 5)
    claimed, barrier = [], threading.Barrier(4)

    def claimer(n):
        barrier.wait()
        while (job := queue.claim(f"claimer-{n}")) is not None:
            claimed.append(job.id)

    threads = [threading.Thread(target=claimer, args=(n,)) for n in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert sorted(claimed) == ids
    assert all(queue.get(job_id).attempts == 1 for job_id in ids)


def test_worker_builds_saves_and_reports_progress(backend, seed_analysis_depth5):
    queue, store = backend
    _submit_seed(queue, seed_analysis_depth5, name="seed")
    worker = _worker(queue, store, _sleeper(seed_analysis_depth5, seconds=1.0, steps=10))
    seen = []
    runner = threading.Thread(target=lambda: seen.append(worker.run_once()))
    runner.start()
    progress = []
    while runner.is_alive():
        job = queue.get(seed_analysis_depth5.key)
        if job.status == "running":
            progress.append((job.progress, job.lease_expires))
        time.sleep(0.05)
    runner.join()
    assert seen[0].status == "ready" and seen[0].progress == 1.0
    assert seen[0].built_by == worker.owner and seen[0].lease_owner is None
    assert store.info(seed_analysis_depth5.key).name == "seed"
    # The heartbeat wrote progress and pushed the lease forward while building.
    assert max(p for p, _ in progress) > 0.3
    assert progress[-1][1] > progress[0][1]


def test_failed_build_fails_the_job_and_the_worker_goes_on(backend, seed_analysis_depth5):
    queue, store = backend
    queue.submit("f" * 64, WENGER_CHABLAT.to_dict(), seed_analysis_depth5.depth)  # first in line: it raises
    _submit_seed(queue, seed_analysis_depth5)

    def builder(geometry, depth, progress):
        if queue.get("f" * 64).status == "running":
            raise ValueError("no workspace at this depth")
        return seed_analysis_depth5

    assert _worker(queue, store, builder).run(exit_when_idle=True) == 2
    failed = queue.get("f" * 64)
    assert failed.status == "failed" and failed.error == "ValueError: no workspace at this depth"
    assert queue.get(seed_analysis_depth5.key).status == "ready"


def test_builder_returning_another_key_fails(backend, seed_analysis_depth5):
    queue, store = backend
    queue.submit("e" * 64, WENGER_CHABLAT.to_dict(), seed_analysis_depth5.depth)
    job = _worker(queue, store, lambda g, d, p: seed_analysis_depth5).run_once()
    assert job.status == "failed" and "not " + "e" * 64 in job.error


def test_expired_lease_is_reclaimed(backend, seed_analysis_depth5):
    queue, store = backend
    _submit_seed(queue, seed_analysis_depth5)
    assert queue.claim("dead-worker").attempts == 1  # and it never heartbeats
    assert queue.claim("other") is None  # the lease still holds
    time.sleep(1.1)
    job = _worker(queue, store, _sleeper(seed_analysis_depth5, seconds=0.1)).run_once()
    assert job.status == "ready" and job.attempts == 2


def test_too_many_lost_workers_fail_the_job(backend, seed_analysis_depth5):
    queue, _ = backend
    _submit_seed(queue, seed_analysis_depth5)
    for attempt in (1, 2):
        assert queue.claim(f"dead-{attempt}").attempts == attempt
        time.sleep(1.1)
    assert queue.claim("next") is None
    job = queue.get(seed_analysis_depth5.key)
    assert job.status == "failed" and "abandoned after 2 attempts" in job.error


def test_worker_that_lost_its_lease_gives_up(backend, seed_analysis_depth5):
    queue, store = backend
    _submit_seed(queue, seed_analysis_depth5)
    worker = _worker(queue, store, _sleeper(seed_analysis_depth5, seconds=1.5, steps=30))
    runner = _building(queue, seed_analysis_depth5.key, worker.run_once)
    # Another worker takes over (as after an expired lease).
    with queue.engine.begin() as connection:
        connection.execute(jobs.update().values(lease_owner="usurper"))
    runner.join()
    job = queue.get(seed_analysis_depth5.key)
    assert job.status == "running" and job.lease_owner == "usurper"
    assert not store.exists(seed_analysis_depth5.key)


def test_stopping_worker_gives_the_job_back(backend, seed_analysis_depth5):
    queue, store = backend
    _submit_seed(queue, seed_analysis_depth5)
    worker = _worker(queue, store, _sleeper(seed_analysis_depth5, seconds=3, steps=60))
    runner = _building(queue, seed_analysis_depth5.key, worker.run)
    worker.stop()
    runner.join(5)
    assert not runner.is_alive()
    job = queue.get(seed_analysis_depth5.key)
    assert (job.status, job.attempts, job.lease_owner) == ("queued", 0, None)


def test_stored_analysis_is_not_rebuilt(backend, seed_analysis_depth5):
    queue, store = backend
    store.save(seed_analysis_depth5)
    _submit_seed(queue, seed_analysis_depth5)
    calls = []
    job = _worker(queue, store, _sleeper(seed_analysis_depth5, calls=calls)).run_once()
    assert job.status == "ready" and calls == []
    assert job.built_by is None  # this worker built nothing


def test_requeue_and_release_owner(backend, seed_analysis_depth5):
    queue, _ = backend
    _submit_seed(queue, seed_analysis_depth5)
    queue.claim("terminated")
    assert queue.release_owner("terminated") == 1
    assert queue.get(seed_analysis_depth5.key).status == "queued"
    queue.mark_ready(seed_analysis_depth5.key, built_by="someone")
    queue.mark_ready(seed_analysis_depth5.key)  # found stored again: the builder stays on record
    assert queue.get(seed_analysis_depth5.key).built_by == "someone"
    queue.requeue(seed_analysis_depth5.key)
    job = queue.get(seed_analysis_depth5.key)
    assert (job.status, job.progress, job.attempts, job.built_by) == ("queued", 0.0, 0, None)


def test_a_jobs_table_without_built_by_gains_the_column(database_url):
    engine = make_engine(database_url)
    # The table as an older release created it: every column but built_by.
    old = sa.MetaData()
    sa.Table("jobs", old, *(sa.Column(column.name, column.type, primary_key=column.primary_key,
                                      nullable=column.nullable)
                            for column in jobs.columns if column.name != "built_by"))
    old.create_all(engine)
    with engine.begin() as connection:
        connection.execute(old.tables["jobs"].insert().values(
            id="c" * 64, geometry=WENGER_CHABLAT.to_dict(), depth=5, status="queued", progress=0.0,
            attempts=0, created_at=sa.func.now(), updated_at=sa.func.now()))
    queue = JobQueue(engine)
    assert "built_by" in {column["name"] for column in sa.inspect(engine).get_columns("jobs")}
    assert queue.get("c" * 64).built_by is None
    queue.mark_ready("c" * 64, built_by="w")
    assert queue.get("c" * 64).built_by == "w"
    JobQueue(engine)  # a second start finds nothing to add
    engine.dispose()


def test_claim_uses_skip_locked_on_postgresql(postgres_url):
    queue = JobQueue(make_engine(postgres_url), lease_seconds=1.0)
    for i in range(2):
        queue.submit(f"{i:064x}", WENGER_CHABLAT.to_dict(), 5)
    # Hold a row lock on the oldest job, as a claimer in mid-transaction does:
    # another claim must skip it, not wait for it (a claim that waited would
    # raise OperationalError at the engine's lock timeout: the holder lets go
    # only after the claim returns).
    with queue.engine.connect() as holder, holder.begin():
        holder.execute(sa.select(jobs.c.id).where(jobs.c.id == f"{0:064x}").with_for_update())
        job = queue.claim("other")
        assert job.id == f"{1:064x}"
    queue.engine.dispose()
