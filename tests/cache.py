"""The environment for a test's subprocess (an example, the CLI): the tests' persistent
compilation cache (tests/conftest.py), so that what it compiles and other tests compiled
already is read from the cache instead of compiled again."""

import os

import jax


def subprocess_env() -> dict[str, str]:
    return dict(
        os.environ,
        JAX_COMPILATION_CACHE_DIR=jax.config.jax_compilation_cache_dir,
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.5",
    )
