"""Test configuration: strict dtype and rank promotion (as equinox's tests do), and JAX's
persistent compilation cache so that CI recompiles as little as possible (shared by the test
workers of pytest-xdist and by the tests' subprocesses, tests/cache.py)."""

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
_cache = os.environ.get(
    "GAUSSGRASP_JAX_CACHE", os.path.join(os.path.dirname(__file__), "..", ".jax_cache")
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


def pytest_collection_modifyitems(config, items):
    """test_demo.py's tests go last: the demo runs the execution program of the tests' config,
    which test_sim_execute.py compiles first thing. Scheduled near the start (pytest-xdist gives
    each worker whole files in collection order), both workers compiled it at the same time;
    last, the demo loads it from the persistent cache."""
    items.sort(key=lambda item: item.path.name == "test_demo.py")  # stable: the rest keep order
