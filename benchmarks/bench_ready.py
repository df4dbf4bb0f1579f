"""Seconds from the server's first HTTP answer to the seed manipulator ready (issue 11, point 4).

The README's run command ends in ``assembly-modes serve``: a fresh
directory, so a fresh SQLite database, and the embedded worker building
``wenger-chablat`` at the default depth.  This script starts that server
from this checkout, polls ``GET /v1/manipulators/wenger-chablat`` four
times a second and reports when the first answer came and when the status
became ``ready``.  ``--cold`` gives the server an empty numba cache
(``NUMBA_CACHE_DIR`` set to a new directory), so the worker compiles every
kernel, as on a machine's first run; without it the kernels load from the
cache numba keeps beside the modules (or in ``NUMBA_CACHE_DIR`` if set).

CPU seconds are those of the server and its worker over the whole run
(``RUSAGE_CHILDREN`` once the server has exited): on a shared machine the
wall time says more about the other jobs than about the build.

Usage::

    python benchmarks/bench_ready.py            # warm
    python benchmarks/bench_ready.py --cold     # empty numba cache
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

POLL_SECONDS = 0.25


def status(port):
    """The seed's status, or None while the server does not answer."""
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/v1/manipulators/wenger-chablat", timeout=5) as answer:
            return json.load(answer)["status"]
    except (urllib.error.URLError, ConnectionError, TimeoutError):
        return None


def measure(port, cold, timeout):
    """Seconds to the first answer and from it to ready, and the server's CPU seconds."""
    root = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}
    with tempfile.TemporaryDirectory() as work, tempfile.TemporaryDirectory() as cache:
        if cold:
            env["NUMBA_CACHE_DIR"] = cache
        started = time.perf_counter()
        server = subprocess.Popen([sys.executable, "-c", "from service.cli import main; main()", "serve",
                                   "--port", str(port), "--log-level", "warning"], cwd=work, env=env)
        first = state = None
        try:
            while state not in ("ready", "failed"):
                if time.perf_counter() - started > timeout:
                    raise TimeoutError(f"not ready after {timeout} s")
                state = status(port)
                if state is not None and first is None:
                    first = time.perf_counter()
                time.sleep(POLL_SECONDS)
            ready = time.perf_counter()
        finally:
            server.terminate()
            server.wait(60)
    cpu = resource.getrusage(resource.RUSAGE_CHILDREN)
    return {"cold": cold, "status": state, "first_answer_seconds": first - started, "ready_seconds": ready - first,
            "server_cpu_seconds": cpu.ru_utime + cpu.ru_stime, "load_average": os.getloadavg()}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cold", action="store_true", help="an empty numba cache: every kernel compiles")
    parser.add_argument("--port", type=int, default=8731)
    parser.add_argument("--timeout", type=float, default=900.0)
    args = parser.parse_args(argv)
    figures = measure(args.port, args.cold, args.timeout)
    print(f"{'cold' if args.cold else 'warm'} numba cache: first answer {figures['first_answer_seconds']:.1f} s "
          f"after start, wenger-chablat {figures['status']} {figures['ready_seconds']:.1f} s after it; "
          f"server and worker {figures['server_cpu_seconds']:.1f} CPU s; load average at the end "
          + " ".join(f"{x:.2f}" for x in figures["load_average"]))
    return figures


if __name__ == "__main__":
    main()
