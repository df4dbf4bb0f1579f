"""The classify hot path: concurrent small requests share one vectorised call, with the same
answers; a manipulator seen ready is trusted for a moment without a database query; the objects
alive at startup are kept out of the collector's generations while the app runs."""
from __future__ import annotations

import gc
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from fastapi.testclient import TestClient

from kinematics import sample_poses
from service.app import create_app
from service.registry import ClassifyBatcher


class _Recording:
    """An analysis whose classify records its batch sizes; the first call is held at a gate,
    so that the requests sent meanwhile are sure to pile up."""

    def __init__(self, analysis):
        self.analysis = analysis
        self.sizes = []
        self.gate = threading.Event()

    def classify(self, poses):
        if not self.sizes:
            self.gate.wait(10)
        self.sizes.append(len(poses))
        return self.analysis.classify(poses)


def test_concurrent_requests_are_batched_with_the_answers_they_get_alone(seed_analysis_depth5):
    rng = np.random.default_rng(11)
    poses = sample_poses(seed_analysis_depth5.geometry, 120, rng)
    # Requests of 1 to 4 poses, some of them outside the workspace.
    poses[::7] += [40.0, 0.0, 0.0]
    requests = np.split(poses, np.cumsum(rng.integers(1, 5, 60))[:-1].clip(max=len(poses)))
    requests = [request for request in requests if len(request)]
    recording = _Recording(seed_analysis_depth5)
    batcher = ClassifyBatcher(max_poses=32)
    with ThreadPoolExecutor(16) as pool:
        futures = [pool.submit(batcher.classify, recording, request) for request in requests]
        recording.gate.set()
        answers = [future.result(timeout=60) for future in futures]
    batcher.stop()
    assert answers == [seed_analysis_depth5.classify(request) for request in requests]
    assert sum(recording.sizes) == sum(len(request) for request in requests)
    assert batcher.requests == len(requests) and batcher.batches == len(recording.sizes)
    # Requests really were put together, never beyond the limit (a single
    # request over it would go alone).
    assert max(recording.sizes) > 4 and max(recording.sizes) <= 32


def test_an_error_reaches_every_request_of_its_batch(seed_analysis_depth5):
    class Broken:
        def classify(self, poses):
            raise ValueError("no such leaf")

    batcher = ClassifyBatcher()
    with pytest.raises(ValueError, match="no such leaf"):
        batcher.classify(Broken(), np.zeros((1, 3)))
    # The thread survived: the next request is answered.
    assert batcher.classify(seed_analysis_depth5, np.array([[10.0, 12.0, 0.5]])) == seed_analysis_depth5.classify(
        np.array([[10.0, 12.0, 0.5]]))
    batcher.stop()
    # Stopped with the app, as the app may be started again: a new thread answers.
    assert batcher.classify(seed_analysis_depth5, np.array([[5.0, 15.0, -2.0]])) == seed_analysis_depth5.classify(
        np.array([[5.0, 15.0, -2.0]]))
    assert batcher.batches == 3
    batcher.stop()

def test_a_ref_seen_ready_skips_the_job_table_for_a_moment(sqlite_url, make_settings, seed_analysis_depth5,
                                                           monkeypatch):
    from kinematics import SEED_NAME
    from octree_store.store import AnalysisStore
    from service.registry import analyses as analyses_module
    from service.registry import Registry
    from service.schemas import ClassifyRequest

    AnalysisStore(sqlite_url).save(seed_analysis_depth5)
    registry = Registry(make_settings(sqlite_url))
    registry.manipulators.register_seed()
    request = ClassifyRequest(poses=[[10.0, 12.0, 0.5]])
    expected = registry.analyses.classify(SEED_NAME, request)
    lookups = []
    find = registry.queue.find
    monkeypatch.setattr(registry.queue, "find", lambda ref: lookups.append(ref) or find(ref))
    clock = [time.monotonic() + 1e6]  # every earlier sighting has expired
    monkeypatch.setattr(analyses_module.time, "monotonic", lambda: clock[0])
    registry.analyses.classify(SEED_NAME, request)  # seen ready now: trusted for READY_REF_SECONDS
    assert lookups == [SEED_NAME]
    clock[0] += analyses_module.READY_REF_SECONDS / 2
    assert registry.analyses.classify(SEED_NAME, request) == expected and lookups == [SEED_NAME]
    clock[0] += analyses_module.READY_REF_SECONDS
    assert registry.analyses.classify(SEED_NAME, request) == expected and lookups == [SEED_NAME] * 2
    # An analysis dropped from memory is never served from the shortcut.
    registry.analyses.cache.discard(seed_analysis_depth5.key)
    registry.analyses.classify(SEED_NAME, request)
    assert lookups == [SEED_NAME] * 3
    registry.close()


def _counting(function):
    """``function`` wrapped to record the most calls running at once, in ``wrapper.most``."""
    running, lock = [0], threading.Lock()

    def wrapper(*args, **kwargs):
        with lock:
            running[0] += 1
            wrapper.most = max(wrapper.most, running[0])
        try:
            time.sleep(0.05)  # long enough for the other threads to pile up
            return function(*args, **kwargs)
        finally:
            with lock:
                running[0] -= 1

    wrapper.most = 0
    return wrapper


@pytest.fixture
def seed_registry(sqlite_url, make_settings, seed_analysis_depth5):
    from octree_store.store import AnalysisStore
    from service.registry import Registry

    AnalysisStore(sqlite_url).save(seed_analysis_depth5)
    registry = Registry(make_settings(sqlite_url, large_classify_concurrency=2, plan_concurrency=2))
    registry.manipulators.register_seed()
    yield registry
    registry.close()


def test_large_requests_are_computed_at_most_n_at_a_time(seed_registry, seed_analysis_depth5, monkeypatch):
    from kinematics import SEED_NAME
    from service.schemas import ClassifyRequest, ClassifyResponse

    analysis = seed_registry.analyses.ready_analysis(SEED_NAME)
    counting = _counting(analysis.classify)
    # An analysis is frozen: the counter goes in its instance dictionary, ahead of the method.
    monkeypatch.setitem(vars(analysis), "classify", counting)
    rng = np.random.default_rng(5)
    requests = [sample_poses(seed_analysis_depth5.geometry, 64, rng) for _ in range(8)]
    with ThreadPoolExecutor(8) as pool:
        answers = list(pool.map(
            lambda poses: seed_registry.analyses.classify(SEED_NAME, ClassifyRequest(poses=poses.tolist())), requests))
    assert counting.most == 2
    assert [answer.results for answer in answers] == [
        ClassifyResponse.from_result(seed_analysis_depth5.classify(poses), seed_analysis_depth5.summary,
                                     seed_analysis_depth5.geometry).results for poses in requests]


@pytest.mark.slow
def test_plans_are_computed_at_most_n_at_a_time(seed_registry, seed_analysis_depth5, monkeypatch):
    from kinematics import SEED_NAME
    from octree_store.planning import plan
    from service.registry import analyses as analyses_module
    from service.schemas import PlanRequest

    counting = _counting(plan)
    monkeypatch.setattr(analyses_module, "plan", counting)
    rng = np.random.default_rng(6)
    pairs = sample_poses(seed_analysis_depth5.geometry, 12, rng).reshape(6, 2, 3)
    with ThreadPoolExecutor(6) as pool:
        answers = list(pool.map(lambda pair: seed_registry.analyses.plan(
            SEED_NAME, PlanRequest(start=pair[0].tolist(), goal=pair[1].tolist())), pairs))
    assert counting.most == 2
    assert [answer.case for answer in answers] == [plan(seed_analysis_depth5, *pair).case for pair in pairs]


def test_the_app_freezes_its_startup_objects_while_it_runs_and_gives_them_back(sqlite_url, make_settings):
    app = create_app(make_settings(sqlite_url))
    gc.unfreeze()
    with TestClient(app) as http:
        frozen = gc.get_freeze_count()
        assert http.get("/healthz").status_code == 200
        # The modules, the app and its schemas at least: tens of thousands of objects.
        assert frozen > 10_000
        # What comes later (each request's objects) is not frozen: it stays collectable.
        assert gc.get_freeze_count() <= frozen
    assert gc.get_freeze_count() == 0
