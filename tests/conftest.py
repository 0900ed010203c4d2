"""Test configuration: strict dtype and rank promotion (as equinox's tests do), and JAX's
persistent compilation cache so that CI recompiles as little as possible (shared by the test
workers of pytest-xdist, by the tests' subprocesses, tests/cache.py, and by later runs:
``$GAUSSGRASP_JAX_CACHE``, else ``~/.cache/gaussgrasp/jax-tests``)."""

import os
import socket

# two test workers (pyproject's addopts): on a GPU neither may take most of its memory up front
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# the demo's clips: MuJoCo renders offscreen through EGL (chosen when MuJoCo is first imported)
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import pytest

jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_numpy_rank_promotion", "raise")
# outside the checkout, so that it outlives a clone: CI on a fresh clone reads the programs an
# earlier run compiled (as a CI's cached directory does); keyed by each program's HLO, JAX and
# XLA's versions, so a changed program compiles anew
_cache = os.environ.get("GAUSSGRASP_JAX_CACHE") or os.path.join(
    os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
    "gaussgrasp",
    "jax-tests",
)
jax.config.update("jax_compilation_cache_dir", os.path.abspath(_cache))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


@pytest.fixture(scope="session")
def free_port():
    """A function that returns a free local TCP port (for viser servers under test)."""

    def pick() -> int:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]

    return pick


# the longest files first (seconds on a cold cache, 2-core CPU, 2026-12-24), so that pytest-xdist's
# two workers end together; test_demo.py third: it runs the execution program of the tests'
# config, which test_sim_execute.py (first) compiles, so it goes to the worker that compiled it
# (each worker takes two files at the start, the first and third to one) and loads it from the
# persistent cache. The rest keep their collection order.
_FIRST = (
    "test_sim_execute.py",  # 430 s
    "test_viz.py",  # 148 s
    "test_demo.py",  # 221 s
    "test_devices.py",  # 145 s (2026-12-24: a subprocess on 4 forced devices)
    "test_sim_objects.py",  # 144 s
    "test_sim_camera.py",  # 134 s
    "test_sim_neighbours.py",  # 101 s
    "test_sim_removal.py",  # 100 s (test_sim_neighbours.py's episode program)
    "test_sim_tasks.py",  # 95 s
    "test_distributed.py",  # 90 s (three table1.py processes)
)


def pytest_collection_modifyitems(config, items):
    """The files in :data:`_FIRST`'s order, then the others (a stable sort)."""
    rank = {name: i for i, name in enumerate(_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(_FIRST)))
