"""A script's ``--device`` as JAX's platform, and its ``--coordinator`` / ``--distributed`` as
``jax.distributed.initialize``. JAX reads ``JAX_PLATFORMS`` when it is imported, and the
processes must be joined before anything starts a backend (``sim`` makes arrays when it is
imported), so a script calls :func:`select_from_argv` first (this module imports JAX only to
join the processes)."""

from __future__ import annotations

import os
from collections.abc import Sequence

__all__ = ["select", "select_from_argv", "join_processes", "join_from_argv"]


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


def _value(argv: list[str], flag: str) -> str | None:
    return argv[argv.index(flag) + 1] if flag in argv[:-1] else None


def join_processes(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    distributed: bool = False,
) -> None:
    """``jax.distributed.initialize``: with ``coordinator`` (``host:port``), ``num_processes``
    and ``process_id``, or (``distributed``) from the cluster's environment (SLURM, Open MPI);
    nothing without either, or once joined. CPU processes exchange through gloo."""
    if coordinator is None and not distributed:
        return
    import jax

    if jax.distributed.is_initialized():
        return
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    kw = {}
    if coordinator is not None:
        kw = dict(
            coordinator_address=coordinator, num_processes=num_processes, process_id=process_id
        )
    jax.distributed.initialize(**kw)


def join_from_argv(argv: Sequence[str]) -> None:
    """:func:`join_processes` from ``--coordinator``, ``--num-processes``, ``--process-id`` and
    ``--distributed`` in a command line."""
    argv = list(argv)
    n, k = _value(argv, "--num-processes"), _value(argv, "--process-id")
    join_processes(
        _value(argv, "--coordinator"),
        None if n is None else int(n),
        None if k is None else int(k),
        "--distributed" in argv,
    )
