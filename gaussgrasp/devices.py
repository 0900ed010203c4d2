"""Batches split over devices: :func:`run_split` runs one compiled program of a fixed chunk of
the batch on every device ``jax.devices()`` lists (or those given), and returns one global
array sharded over them (``NamedSharding`` over a one-axis ``Mesh``).

Why fixed chunks: XLA compiles a program for the shape it is given, and the same rows can come
out of a batch of 10 and a batch of 40 a few float32 roundings apart (beta by up to 2e-4 rad
after the planner's refinement). Every row here is computed in a chunk of one size, at the same
place in its chunk, whatever the device count: the same batch on one device and on four gives
the same numbers, bit for bit. The padding (copies of the last row) is cut off the result.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["resolve_devices", "default_chunk", "run_split"]


def resolve_devices(devices: Any = None) -> list:
    """The devices a batch is split over: ``None`` every device of this process (``jax.local_devices()``), ``1``
    (or any positive integer ``n``) the first ``n`` of them, or a sequence of ``jax.Device``."""
    avail = jax.local_devices()
    if devices is None:
        return list(avail)
    if isinstance(devices, (bool, np.bool_)):
        raise TypeError(
            f"devices must be None, a device count or a list of devices; got {devices!r}"
        )
    if isinstance(devices, (int, np.integer)):
        if not 1 <= devices <= len(avail):
            raise ValueError(
                f"devices={devices}: this process has {len(avail)} device(s) ({avail[0].platform})"
            )
        return list(avail[: int(devices)])
    if (
        isinstance(devices, Sequence)
        and devices
        and all(isinstance(d, jax.Device) for d in devices)
    ):
        if len(set(devices)) != len(devices):
            raise ValueError(f"devices lists a device twice: {list(devices)}")
        return list(devices)
    raise TypeError(
        f"devices must be None, a device count or a non-empty list of jax.Device; got {devices!r}"
    )


def default_chunk(cpu: int, accelerator: int) -> int:
    """The chunk a program runs in by default: ``cpu`` rows on a CPU, ``accelerator`` on a GPU
    (one program of many rows keeps a GPU busy; a CPU gains nothing from it)."""
    return cpu if jax.default_backend() == "cpu" else accelerator


def run_split(
    fn: Callable, batch: Any, n: int, chunk: int, devices: Sequence, static: tuple = ()
) -> Any:
    """``fn(rows, *static)`` over the ``n`` rows of the pytree ``batch`` (leading axis), in
    chunks of ``min(chunk, n)`` rows, the chunks split evenly over ``devices`` in order (device
    ``d`` runs chunks ``d * k ... (d + 1) * k - 1`` one after the other), each on its device;
    returns ``fn``'s pytree of arrays with the leading axis ``n``. Sharded over the devices by
    rows (``NamedSharding``, axis ``'batch'``) where their number divides the padded rows and
    no padding is cut, else the first ``n`` rows of that array."""
    if n < 1:
        raise ValueError("run_split needs at least one row")
    chunk = int(min(chunk, n))
    devs = list(devices)
    per_dev = math.ceil(math.ceil(n / chunk) / len(devs)) * chunk
    total = per_dev * len(devs)
    take = np.minimum(np.arange(total), n - 1)
    shards = []
    for d, dev in enumerate(devs):
        outs = []
        for start in range(d * per_dev, (d + 1) * per_dev, chunk):
            rows = jax.device_put(
                jax.tree.map(lambda x, s=start: jnp.asarray(x)[take[s : s + chunk]], batch), dev
            )
            outs.append(fn(rows, *static))
        shards.append(
            outs[0] if len(outs) == 1 else jax.tree.map(lambda *xs: jnp.concatenate(xs), *outs)
        )
    mesh = Mesh(np.array(devs), ("batch",))
    sharding = NamedSharding(mesh, PartitionSpec("batch"))

    def assemble(*parts):
        shape = (total,) + tuple(parts[0].shape[1:])
        return jax.make_array_from_single_device_arrays(shape, sharding, list(parts))

    out = jax.tree.map(assemble, *shards)
    return out if total == n else jax.tree.map(lambda x: x[:n], out)
