"""A script's ``--device`` as JAX's platform. JAX reads ``JAX_PLATFORMS`` when it is imported,
so a script calls :func:`select_from_argv` first, before anything imports JAX (this module
imports nothing that does)."""

from __future__ import annotations

import os
from collections.abc import Sequence

__all__ = ["select", "select_from_argv"]


def select(device: str | None) -> None:
    """``'cpu'`` or ``'gpu'`` as ``JAX_PLATFORMS`` (None: JAX's own choice)."""
    if device == "cpu":
        os.environ["JAX_PLATFORMS"] = "cpu"
    elif device == "gpu":
        os.environ["JAX_PLATFORMS"] = "cuda"


def select_from_argv(argv: Sequence[str]) -> None:
    """:func:`select` of the value after ``--device`` in a command line, if there is one."""
    argv = list(argv)
    if "--device" in argv[:-1]:
        select(argv[argv.index("--device") + 1])
