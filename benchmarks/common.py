"""What every benchmark records about where it ran."""

from __future__ import annotations

import os
import platform

import jax


def device_info() -> dict:
    """The default JAX device and the host CPU: platform, device kind, CPU model, core count."""
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    dev = jax.devices()[0]
    return dict(platform=dev.platform, kind=dev.device_kind, cpu=cpu, cpu_count=os.cpu_count())


def hardware_name(info: dict) -> str:
    """The card for a GPU run, the CPU and its cores for a CPU run."""
    return (
        info["kind"] if info["platform"] != "cpu" else f"{info['cpu']} ({info['cpu_count']} cores)"
    )
