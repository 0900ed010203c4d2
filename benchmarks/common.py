"""What every benchmark records about where it ran."""

from __future__ import annotations

import inspect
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


def run_facts(info: dict) -> dict:
    """Where and when a benchmark ran: hardware, device, versions, date."""
    import time

    import mujoco

    return dict(
        hardware=hardware_name(info),
        device=info,
        versions=dict(jax=jax.__version__, mujoco=mujoco.__version__),
        date=time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    )


def write_results(json_path, doc: dict, markdown: list[str]) -> None:
    """``doc`` as JSON at ``json_path`` and the markdown lines beside it (``.md``)."""
    import json
    from pathlib import Path

    path = Path(json_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2) + "\n")
    path.with_suffix(".md").write_text("\n".join(markdown))
    print(f"wrote {path}, {path.with_suffix('.md')}")


def resolve_objects_or_exit(objects):
    """:func:`sim.objects.resolve_objects`, a misspelt name a SystemExit that names it (before
    anything runs)."""
    from sim.objects import resolve_objects

    try:
        return resolve_objects(list(objects))
    except (KeyError, ValueError) as e:
        raise SystemExit(str(e.args[0] if e.args else e)) from None


def parse_exec_params(items) -> dict[str, float | tuple[float, ...]]:
    """``NAME=NUMBER`` overrides of :meth:`sim.execute.ExecParams.create`'s numbers,
    ``control.NAME=NUMBER`` of :meth:`sim.control.ControlParams.create`'s (the vector field and
    the IK: ``control.repel_margin``, ...) and ``cost.NAME=NUMBER`` of the planner's
    :meth:`gaussgrasp.cost.CostParams.create` (``cost.obstacle_weight``, ...), checked by them (a
    SystemExit that names a bad one, before anything runs). A pair is written with a comma:
    ``cost.delta_range=0.02,0.1``. :func:`exec_param_options` turns them into
    ``ExecParams.create``'s arguments."""
    import inspect

    from gaussgrasp.cost import CostParams
    from sim.control import ControlParams
    from sim.execute import ExecParams

    known = set(inspect.signature(ExecParams.create).parameters) - {"control_params", "search"}
    known |= {"control." + k for k in inspect.signature(ControlParams.create).parameters}
    known |= {"cost." + k for k in inspect.signature(CostParams.create).parameters}
    pairs = {  # the options whose default is a tuple of numbers (cost.delta_range, ...)
        "cost." + k
        for k, v in inspect.signature(CostParams.create).parameters.items()
        if isinstance(v.default, tuple)
    }
    overrides: dict[str, float | tuple[float, ...]] = {}
    for item in items:
        name, eq, value = item.partition("=")
        if not eq or name not in known:
            raise SystemExit(
                f"--param {item!r}: expected NAME=NUMBER with NAME one of {sorted(known)}"
            )
        try:
            numbers = tuple(float(v) for v in value.split(","))
        except ValueError:
            raise SystemExit(
                f"--param {item!r}: {value!r} is not a number (or numbers joined by commas)"
            ) from None
        if (len(numbers) > 1) != (name in pairs):
            want = "numbers joined by commas" if name in pairs else "one number"
            raise SystemExit(f"--param {item!r}: {name} takes {want}")
        overrides[name] = numbers if name in pairs else numbers[0]
    try:
        ExecParams.create(**exec_param_options(overrides))
    except (TypeError, ValueError) as e:
        raise SystemExit(f"--param: {e}") from None
    return overrides


def exec_param_options(overrides: dict[str, float]) -> dict:
    """:func:`parse_exec_params`' overrides as ``ExecParams.create``'s (and ``run_trials``')
    keyword arguments: the ``control.`` ones become one ``control_params``, the ``cost.`` ones
    one ``search`` (``ExecParams``' default search with those cost options)."""
    from gaussgrasp.plan import SearchParams
    from sim.control import ControlParams
    from sim.execute import BETA_RANGE, ExecParams

    def part(prefix):
        return {k[len(prefix) :]: v for k, v in overrides.items() if k.startswith(prefix)}

    out = {k: v for k, v in overrides.items() if not k.startswith(("control.", "cost."))}
    if ctrl := part("control."):
        out["control_params"] = ControlParams.create(**ctrl)
    if cost := part("cost."):
        default = inspect.signature(ExecParams.create).parameters["pre_distance"].default
        cost.setdefault("approach_distance", out.get("pre_distance", default))
        out["search"] = SearchParams.create(beta_range=BETA_RANGE, **cost)
    return out
