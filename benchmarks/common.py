"""What every benchmark records about where it ran."""

from __future__ import annotations

import inspect
import os
import platform
from pathlib import Path

import jax

TABLE1_BATCH = 750
"""Table I's worlds per compiled batch (``table1.py --batch-size``, ``diagnose.py --like-table1``):
the pre-registered runs of 2026-12-23 ran in batches of 750 on an 80 GB H100 (15 x 100 at once ran
out of memory in the perception, which is now chunked, ``sim.camera.PERCEIVE_CHUNK``; the
execution of 1500 at once is not yet tried). Each batch draws from streams of its own
(``sim.trials.batch_streams``): another batch size gives other worlds after the first batch."""


def compilation_cache() -> Path:
    """Turn on the benchmarks' persistent compilation cache and return its folder: the one
    already set is kept (``$JAX_COMPILATION_CACHE_DIR``, which JAX reads itself, or a caller's
    ``jax.config``, such as the tests' cache when a test calls a script's ``main``); else
    ``.jax_cache`` in the checkout. Never moves a cache that is set: a script's ``main`` run inside
    another program would otherwise send that program's later compiles to another folder."""
    if not jax.config.jax_compilation_cache_dir:
        here = Path(__file__).resolve().parents[1] / ".jax_cache"
        jax.config.update("jax_compilation_cache_dir", str(here))
    return Path(jax.config.jax_compilation_cache_dir)


def table1_params():
    """Table I's execution numbers (:func:`benchmarks.table1.table1_config`'s, which
    ``diagnose.py --like-table1`` records): the hold after the lift in 1/120 s steps
    (``benchmarks/results/preregistration_gpu_hold120.md``) and a touch nearer a believed
    neighbour than the target a collision (:attr:`sim.episode.ContactRules.nearest_contact`,
    chosen by the sweep of 2026-12-24, ``benchmarks/results/sweep36_*``), and a pinch's torque
    scaled by the perceived target's size (``GripParams.torque_per_litre``: 1 N m a litre, 0.1
    to 0.5 N m; exact perception, no clutter, seed 3, 8 worlds each on the 2-core CPU: Paper cup
    0 -> 3, White Porcelain cup 3 -> 8 lifted, Tape roll, Can of Peas, Nivea Shower gel 8 and
    Green Teapot 5 unchanged), and the hand pre-shaped for the believed width
    (``GripParams.preshape``, opening at ``preshape_rate``: lifted 1100 against 1069 of 1500,
    p = 0.0075, neighbours undisturbed 1210 against 1206; seed 23 on one H200,
    ``benchmarks/results/preregistration_issue35_preshape_ramp_result.md``)."""
    from sim.episode import ContactRules, EpisodeParams, GripParams

    return EpisodeParams(
        grip=GripParams(hold_step_factor=2, torque_per_litre=1.0, min_torque=0.1, preshape=True),
        contact=ContactRules(nearest_contact=True),
    )


def table1_hand():
    """Table I's 3-finger hand (:func:`benchmarks.table1.table1_config`'s, which ``diagnose.py
    --like-table1`` records): the paper's dimensions with torsional friction at the fingertips
    (``HandDims.tip_condim = 4``: lifted 1160 against 1069 of 1500, p = 1e-9, every neighbour
    left in place 1227 against 1194, p = 0.007; seed 24 on one H100,
    ``benchmarks/results/preregistration_issue35_tipcondim_result.md``). The library's default
    stays condim 3."""
    from sim.grippers import HandDims

    return HandDims(tip_condim=4)


def cpu_facts(cpuinfo: str) -> dict:
    """Model name, family / model numbers and the widest vector instructions of the first CPU in
    ``/proc/cpuinfo``'s text (keys missing from it are left out): machines of one "model name"
    (the shared 2-core "AMD EPYC") can differ in these, and XLA compiles for the host's
    instructions (capping them, ``XLA_FLAGS=--xla_cpu_max_isa=AVX``, moved 8 of 120 Table I seed
    13 trials' contact steps; ``AVX2`` against AVX-512 none)."""
    fields: dict[str, str] = {}
    for line in cpuinfo.splitlines():
        if not line.strip():
            if fields:
                break  # the first processor's block only
            continue
        key, sep, value = line.partition(":")
        if sep:
            fields.setdefault(key.strip(), value.strip())
    out: dict = {}
    if "model name" in fields:
        out["cpu"] = fields["model name"]
    for key, name in (("cpu family", "cpu_family"), ("model", "cpu_model")):
        if fields.get(key, "").isdigit():
            out[name] = int(fields[key])
    flags = set(fields.get("flags", "").split())
    for flag, simd in (("avx512f", "AVX-512"), ("avx2", "AVX2"), ("avx", "AVX"), ("sse2", "SSE2")):
        if flag in flags:
            out["simd"] = simd
            break
    return out


def device_info() -> dict:
    """The default JAX device and the host CPU: platform, device kind, CPU model (with
    :func:`cpu_facts`' family, model and vector instructions where ``/proc/cpuinfo`` has
    them), core count."""
    facts: dict = {}
    try:
        with open("/proc/cpuinfo") as f:
            facts = cpu_facts(f.read())
    except OSError:
        pass
    dev = jax.devices()[0]
    return dict(
        platform=dev.platform,
        kind=dev.device_kind,
        cpu=facts.pop("cpu", platform.processor()),
        cpu_count=os.cpu_count(),
        **facts,
    )


def hardware_name(info: dict) -> str:
    """The card for a GPU run; for a CPU run the CPU and its cores, with its family / model and
    vector instructions where they are known (see :func:`cpu_facts`)."""
    if info["platform"] != "cpu":
        return info["kind"]
    extra = [f"{info['cpu_count']} cores"]
    if "cpu_family" in info and "cpu_model" in info:
        extra.append(f"family {info['cpu_family']} model {info['cpu_model']}")
    if "simd" in info:
        extra.append(info["simd"])
    return f"{info['cpu']} ({', '.join(extra)})"


def sim_versions() -> dict[str, str]:
    """The versions a simulated result depends on: jax, jaxlib, mujoco, mujoco-mjx, numpy
    (``"missing"`` for one not installed): with :func:`cpu_facts`, what to compare first when a
    rerun does not reproduce a JSON. (Table I seed 13 on one machine: MuJoCo 4.1.0 and 4.2.0
    gave the same results to the bit; another session's machine moved 9 of 120 trials' contact
    steps.)"""
    from importlib import metadata

    out = {}
    for name in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy"):
        try:
            out[name.replace("-", "_")] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name.replace("-", "_")] = "missing"
    return out


def run_facts(info: dict) -> dict:
    """Where and when a benchmark ran: hardware, device, versions, date."""
    import time

    return dict(
        hardware=hardware_name(info),
        device=info,
        versions=sim_versions(),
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


def param_paths() -> dict[str, object]:
    """The dotted paths of :class:`sim.episode.EpisodeParams`' numbers (``contact.target_margin``,
    ``grip.hold_step_factor``, ...) with their defaults."""
    import dataclasses

    from sim.episode import EpisodeParams

    out: dict[str, object] = {}

    def walk(obj, prefix):
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if f.name in ("control", "search"):
                continue
            if dataclasses.is_dataclass(v):
                walk(v, prefix + f.name + ".")
            else:
                out[prefix + f.name] = v

    walk(EpisodeParams(), "")
    return out


def parse_exec_params(items) -> dict[str, float | tuple[float, ...]]:
    """``PATH=NUMBER`` overrides of :class:`sim.episode.EpisodeParams`' numbers by their dotted
    paths (``contact.target_margin=0.1``; :func:`param_paths`), ``control.NAME=NUMBER`` of
    :meth:`sim.control.ControlParams.create`'s (the vector field and the IK) and
    ``cost.NAME=NUMBER`` of the planner's :meth:`gaussgrasp.cost.CostParams.create`, checked by
    them (a SystemExit that names a bad one, before anything runs). A pair or a triple is written
    with commas: ``cost.delta_range=0.02,0.1``. :func:`apply_params` applies them."""

    from gaussgrasp.cost import CostParams
    from sim.control import ControlParams

    paths = param_paths()
    known = set(paths)
    known |= {"control." + k for k in inspect.signature(ControlParams.create).parameters}
    known |= {"cost." + k for k in inspect.signature(CostParams.create).parameters}
    tuples = {k for k, v in paths.items() if isinstance(v, tuple)} | {
        "cost." + k
        for k, v in inspect.signature(CostParams.create).parameters.items()
        if isinstance(v.default, tuple)
    }
    overrides: dict[str, float | tuple[float, ...]] = {}
    for item in items:
        name, eq, value = item.partition("=")
        if not eq or name not in known:
            raise SystemExit(f"--param {item!r}: expected PATH=NUMBER{_did_you_mean(name, known)}")
        try:
            numbers = tuple(float(v) for v in value.split(","))
        except ValueError:
            raise SystemExit(
                f"--param {item!r}: {value!r} is not a number (or numbers joined by commas)"
            ) from None
        if (len(numbers) > 1) != (name in tuples):
            want = "numbers joined by commas" if name in tuples else "one number"
            raise SystemExit(f"--param {item!r}: {name} takes {want}")
        value = numbers if name in tuples else numbers[0]
        default = paths.get(name)
        if isinstance(default, bool):  # a switch: 0 or 1
            value = bool(value)
        elif isinstance(default, int):
            value = int(value)
        overrides[name] = value
    try:
        apply_params(overrides)
    except (TypeError, ValueError) as e:
        raise SystemExit(f"--param: {e}") from None
    return overrides


def _did_you_mean(name: str, known: set[str]) -> str:
    """'; did you mean ...?' for a misspelt or unprefixed path (its leaf's name, or close ones),
    else the list of paths."""
    import difflib

    near = sorted(k for k in known if k.rsplit(".", 1)[-1] == name)
    near = near or difflib.get_close_matches(name, sorted(known), n=3)
    if near:
        return f"; did you mean {' or '.join(near)}?"
    return f" with PATH one of {sorted(known)}"


def apply_params(overrides: dict, params=None):
    """``params`` (default :class:`sim.episode.EpisodeParams`' defaults) with
    :func:`parse_exec_params`' overrides: the ``control.`` ones make one ``ControlParams``, the
    ``cost.`` ones one search (the default search with those cost options)."""
    from gaussgrasp.plan import SearchParams
    from sim.control import ControlParams
    from sim.episode import BETA_RANGE, EpisodeParams

    params = EpisodeParams() if params is None else params

    def part(prefix):
        return {k[len(prefix) :]: v for k, v in overrides.items() if k.startswith(prefix)}

    plain = {k: v for k, v in overrides.items() if not k.startswith(("control.", "cost."))}
    params = params.replace(**plain)
    if ctrl := part("control."):
        params = params.replace(control=ControlParams.create(**ctrl))
    cost = part("cost.")
    if cost or "approach.pre_distance" in plain:  # the cost's approach from the pre-grasp pose
        cost.setdefault("approach_distance", params.approach.pre_distance)
        params = params.replace(search=SearchParams.create(beta_range=BETA_RANGE, **cost))
    return params
