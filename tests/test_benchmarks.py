"""The benchmark scripts' argument checks: a misspelt object or run label stops before any run
(and before any compile), with a message that names it."""

import dataclasses
import json
import re
from pathlib import Path

import jax
import pytest

from benchmarks import pool_pairs, summary, table1


def test_table1_rejects_an_unknown_object_before_running(tmp_path: Path):
    with pytest.raises(SystemExit, match="unknown object 'Salt shakr'.*Salt shaker"):
        table1.main(trials=1, objects=("Sponge", "Salt shakr"), json=tmp_path / "t.json")
    assert not (tmp_path / "t.json").exists()


def test_table1_rejects_an_unknown_compare_label_before_running(tmp_path: Path):
    with pytest.raises(SystemExit, match="unknown --compare run 'blnd'.*'blind'"):
        table1.main(trials=1, objects=("Sponge",), compare=("blnd",), json=tmp_path / "t.json")
    assert not (tmp_path / "t.json").exists()


def test_table1_compare_runs_a_labelled_sweep_point_or_names_what_is_wrong(tmp_path: Path):
    base = table1.table1_config()
    known = dict(sum(table1.comparisons(base), []))
    label, cfg = table1._compare_run(
        "margin 2 cm: contact.target_margin=0.02 contact.oracle=1", known, base
    )
    assert label == "margin 2 cm"
    assert cfg.params.contact.target_margin == 0.02 and cfg.params.contact.oracle is True
    assert cfg.world == base.world and cfg.params.sensing == base.params.sensing
    assert table1._compare_run("blind", known, base) == ("blind", known["blind"])
    for item, why in [
        ("m: contact.target_margn=0.02", "did you mean contact.target_margin"),
        ("m:", "expected 'LABEL: PATH=NUMBER ...'"),
        ("blind: retry=0", "'blind' is a known run's label"),
    ]:
        with pytest.raises(SystemExit, match=why):
            table1.main(trials=1, objects=("Sponge",), compare=(item,), json=tmp_path / "t.json")
    assert not (tmp_path / "t.json").exists()


def test_diagnose_rejects_bad_arguments_before_running(capsys):
    from benchmarks import diagnose

    capsys.readouterr()  # what importing printed (mujoco.mjx's note on the missing warp)
    with pytest.raises(SystemExit, match="unknown object 'Salt shakr'"):
        diagnose.diagnose(diagnose.Args(objects=("Salt shakr",)))
    with pytest.raises(SystemExit, match="'sensing.torque_treshold=0.1'.*did you mean sensing.t"):
        diagnose.diagnose(diagnose.Args(param=("sensing.torque_treshold=0.1",)))
    # a name without its group: the path it means
    with pytest.raises(SystemExit, match="did you mean sensing.torque_threshold\\?"):
        diagnose.diagnose(diagnose.Args(param=("torque_threshold=0.1",)))
    with pytest.raises(SystemExit, match="'abc' is not a number"):
        diagnose.diagnose(diagnose.Args(param=("sensing.torque_threshold=abc",)))
    with pytest.raises(SystemExit, match="torque_threshold must be positive"):
        diagnose.diagnose(diagnose.Args(param=("sensing.torque_threshold=0",)))
    with pytest.raises(SystemExit, match="--trials must be at least 1"):
        diagnose.diagnose(diagnose.Args(trials=0))
    with pytest.raises(SystemExit, match="--rounds must be at least 1"):
        diagnose.diagnose(diagnose.Args(rounds=0))
    with pytest.raises(SystemExit, match="--p-hidden must be in"):
        diagnose.diagnose(diagnose.Args(p_hidden=-0.1))
    with pytest.raises(SystemExit, match="--tip-condim: HandDims.tip_condim must be 3, 4 or 6"):
        diagnose.diagnose(diagnose.Args(tip_condim=5))
    assert capsys.readouterr().out == ""  # nothing ran


def test_diagnose_overrides_reach_the_execution_parameters():
    from benchmarks import diagnose

    p = diagnose.parse_params(("sensing.torque_threshold=0.05", "transit.via_height=0.08"))
    assert p.sensing.torque_threshold == pytest.approx(0.05)
    assert p.transit.via_height == pytest.approx(0.08)
    default = diagnose.EpisodeParams()
    assert diagnose.parse_params(()) == default
    # a switch by 0 or 1, an integer as an integer
    q = diagnose.parse_params(("contact.expected_contacts=0", "grip.hold_step_factor=2", "retry=0"))
    assert q.contact.expected_contacts is False and q.retry is False
    assert q.grip.hold_step_factor == 2 and isinstance(q.grip.hold_step_factor, int)
    # control.NAME: the vector field's numbers, the others at their defaults
    c = diagnose.parse_params(("control.repel_margin=0.06", "contact.target_margin=0.05"))
    assert float(c.control.repel_margin) == pytest.approx(0.06)
    assert c.contact.target_margin == pytest.approx(0.05)
    assert float(c.control.repel_gain) == pytest.approx(float(default.control.repel_gain))
    # a pair with a comma (cost.delta_range), the other cost options at their defaults
    d = diagnose.parse_params(("cost.delta_range=0.03,0.1",))
    assert float(d.search.cost.delta_min) == pytest.approx(0.03)
    assert float(d.search.cost.delta_max) == pytest.approx(0.1)
    assert float(d.search.cost.delta_charge) == pytest.approx(
        float(default.search.cost.delta_charge)
    )
    # the pre-grasp distance moves the cost's approach with it
    a = diagnose.parse_params(("approach.pre_distance=0.1",))
    assert float(a.search.cost.approach_distance) == pytest.approx(0.1)
    # each bad one is a SystemExit that names it
    for item, match in (
        ("control.repel_margn=0.06", "control.repel_margn"),
        ("control.repel_margin=-1", "repel_margin"),
        ("cost.delta_range=0.1", "cost.delta_range takes numbers joined by commas"),
        ("sensing.torque_threshold=0.05,0.1", "torque_threshold takes one number"),
        ("sensing.torque_threshold=0", "torque_threshold must be positive"),
        ("cost.delta_range=0.2,0.1", "delta_range must satisfy"),
    ):
        with pytest.raises(SystemExit, match=match):
            diagnose.parse_params((item,))


def test_table1_rejects_a_bad_param_before_running(tmp_path: Path):
    with pytest.raises(SystemExit, match="'contact.target_margn=0.08'.*PATH=NUMBER"):
        table1.main(
            trials=1,
            objects=("Sponge",),
            param=("contact.target_margn=0.08",),
            json=tmp_path / "t.json",
        )
    assert not (tmp_path / "t.json").exists()


def test_table1_takes_the_config_tree_from_its_command_line(tmp_path: Path, capsys, monkeypatch):
    """``table1.py``'s options are the ``sim.TrialConfig`` tree's (tyro): a nested option reaches
    the run's config, and a bad value is named before anything runs."""
    import tyro

    out = tmp_path / "t.json"
    with pytest.raises(SystemExit):
        tyro.cli(table1.main, args=["--world.p-hidden", "1.5", "--json", str(out)])
    said = lambda: " ".join(re.sub(r"[│|]", " ", capsys.readouterr().err).split())  # noqa: E731
    assert "p_hidden must be in [0, 1]; got 1.5" in said()
    with pytest.raises(SystemExit):
        tyro.cli(table1.main, args=["--params.sensing.torque-threshold", "0"])
    assert "torque_threshold must be positive" in said()
    assert not out.exists()
    import sim

    seen = {}

    def fake_run_trials(objects, trials, **kw):
        seen.update(kw)
        return _one_lifted_sponge()

    monkeypatch.setattr(sim, "run_trials", fake_run_trials)
    args = ["--objects", "Sponge", "--trials", "1", "--json", str(out), "--world.p-hidden", "1"]
    args += ["--params.no-retry", "--params.contact.target-margin", "0.05", "--rounds", "3"]
    tyro.cli(table1.main, args=args)
    cfg = seen["config"]
    assert cfg.world.p_hidden == 1.0 and cfg.rounds == 3 and cfg.params.retry is False
    assert cfg.params.contact.target_margin == 0.05
    assert cfg.params.grip.hold_step_factor == 2  # table1's default hold, the rest as given
    assert cfg.episode.hand.tip_condim == 4  # table1's fingertips (benchmarks.common.table1_hand)
    doc = json.loads(out.read_text())
    assert doc["config"]["world"]["p_hidden"] == 1.0 and doc["rounds"] == 3
    assert doc["config"]["episode"]["hand"]["tip_condim"] == 4
    assert "tof blind" in doc["runs"]
    tyro.cli(table1.main, args=[*args, "--episode.hand.tip-condim", "3"])  # the point contacts
    assert seen["config"].episode.hand.tip_condim == 3


def _script(*args: str):
    """A benchmark script run as the README runs it (``python benchmarks/NAME.py``, no package
    on the path), from the repository's root."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    return subprocess.run(
        [sys.executable, *args], cwd=root, capture_output=True, text=True, timeout=300
    )


def test_diagnose_runs_as_a_script_and_names_a_bad_argument():
    r = _script("benchmarks/diagnose.py", "--trials", "0")
    assert r.returncode != 0
    assert "--trials must be at least 1" in r.stderr


def test_table1_writes_a_control_param_as_its_number(tmp_path: Path, monkeypatch):
    """--param control.NAME reaches run_trials as ControlParams and the JSON as the number (a
    ControlParams in the run's options once made the JSON unwritable after a whole run). The
    simulation is replaced by a recorder of its arguments and a one-trial result."""

    import sim

    seen = {}

    def fake_run_trials(objects, trials, **kw):
        seen.update(kw)
        return _one_lifted_sponge()

    monkeypatch.setattr(sim, "run_trials", fake_run_trials)
    out = tmp_path / "t.json"
    cache = jax.config.jax_compilation_cache_dir
    table1.main(
        trials=1,
        objects=("Sponge",),
        param=(
            "control.repel_margin=0.06",
            "contact.target_margin=0.07",
            "cost.obstacle_weight=3",
        ),
        config=dataclasses.replace(
            table1.TABLE1, world=dataclasses.replace(table1.TABLE1.world, p_hidden=1.0)
        ),
        json=out,
    )
    # the tests' compilation cache stays where it was (a script's main called in a process
    # keeps the cache that process set: benchmarks.common.compilation_cache)
    assert jax.config.jax_compilation_cache_dir == cache
    p = seen["config"].params
    assert float(p.control.repel_margin) == pytest.approx(0.06)
    assert p.contact.target_margin == pytest.approx(0.07)
    # cost.*: the planner's search with that cost option, the rest the default search's
    assert float(p.search.cost.obstacle_weight) == pytest.approx(3.0)
    assert float(p.search.cost.approach_distance) == pytest.approx(0.13)
    assert seen["config"].world.p_hidden == 1.0
    doc = json.loads(out.read_text())
    assert doc["params"] == {
        "control.repel_margin": 0.06,
        "contact.target_margin": 0.07,
        "cost.obstacle_weight": 3.0,
    }
    assert doc["p_hidden"] == 1.0
    assert "a hidden obstacle with probability 1," in out.with_suffix(".md").read_text()
    options = next(iter(doc["runs"].values()))["options"]
    assert options["param"]["control.repel_margin"] == 0.06
    assert options["param"]["cost.obstacle_weight"] == 3.0
    # the config as JSON: the parameter arrays are named by --param alone
    assert (
        "control" not in options["config"]["params"] and "search" not in options["config"]["params"]
    )
    assert options["config"]["params"]["contact"]["target_margin"] == pytest.approx(0.07)


def test_table1_pairs_the_runs_trial_by_trial_with_a_sign_test():
    """Counted by hand: 7 trials, the closed loop alone lifts 3 and the blind grasp alone 1;
    the two-sided sign test on those 4 is 2 * (C(4,0) + C(4,1)) / 2**4 = 0.625. Five trials
    that only the first lifts: 2 / 2**5 = 0.0625."""

    def run(success: str, clean: str | None = None) -> dict:
        per = {"success": success, "first_attempt_success": success}
        return {"per_trial": per if clean is None else dict(per, clean=clean)}

    text = table1._paired_table({"tof": run("1110110"), "blind": run("0010011")})
    assert "lifted: both 2, neither 1, only tof 3, only blind 1" in text
    assert "on the 4 that differ: p = 0.625" in text
    assert "clean:" not in text  # neither run recorded its obstacle contacts
    # clean grasps compared alike, on their own strings (3 only tof: p = 2 / 2**3 = 0.25)
    text = table1._paired_table(
        {"tof": run("1110110", "1100110"), "blind": run("0010011", "0000010")}
    )
    assert "clean: both 1, neither 3, only tof 3, only blind 0" in text
    assert "on the 3 that differ: p = 0.25" in text
    text = table1._paired_table({"tof": run("11111"), "blind": run("00000")})
    assert "only tof 5, only blind 0" in text and "p = 0.0625" in text
    # the push (N s), trial by trial where either touched: here tof less in 3 (0.2 < 1.5,
    # 0 < 0.4, 0.1 < 9), more in 1 (2 > 0.5), the same in 1, untouched by both in 1: of the 4
    # that differ p = 0.625 as above
    push = {
        "tof": {"per_trial": {"obstacle_impulse_ns": [0.2, 0.0, 2.0, 0.0, 0.1, 3.0]}},
        "blind": {"per_trial": {"obstacle_impulse_ns": [1.5, 0.4, 0.5, 0.0, 9.0, 3.0]}},
    }
    text = table1._paired_table(push)
    assert "the push on the obstacles (N s): of the 5 trials where either touched one, tof " in text
    assert "pushed less in 3, more in 1 (sign test: p = 0.625); summed 5.3 against 14.4" in text
    assert "first round" not in text
    # the first round's alone (the blind grasp has one round), where recorded: 1 less, 0 more
    push["tof"]["per_trial"]["first_round_obstacle_impulse_ns"] = [0.2, 0.0, 0.0, 0.0, 0.0, 0.0]
    push["blind"]["per_trial"]["first_round_obstacle_impulse_ns"] = [1.5, 0.0, 0.0, 0.0, 0.0, 0.0]
    text = table1._paired_table(push)
    assert "the first round's push (N s): of the 1 trials where either touched one, tof" in text
    assert "pushed less in 1, more in 0 (sign test: p = 1); summed 0.2 against 1.5" in text
    # one run, or a run without per-trial results (an older JSON), or other worlds: nothing
    assert table1._paired_table({"tof": run("101")}) == ""
    assert table1._paired_table({"tof": run("101"), "old": {}}) == ""
    assert table1._paired_table({"tof": run("101"), "blind": run("1011")}) == ""


def test_pool_pairs_joins_the_files_trial_by_trial(tmp_path: Path, capsys):
    """Two seeds' files pooled: the counts are those of the joined series, counted by hand
    (lifted: only tof 3 + 1, only blind 1 + 0 -> p = 2 * 5 / 2**5 = 0.375; first-round push
    less 1 + 1, more 0 + 1), a label only one file has is left out, and bad files are named."""

    def doc(success: str, push_tof: list, push_blind: list, extra: bool = False) -> dict:
        runs = {
            "tof": {
                "per_trial": {"success": success[0], "first_round_obstacle_impulse_ns": push_tof}
            },
            "blind": {
                "per_trial": {"success": success[1], "first_round_obstacle_impulse_ns": push_blind}
            },
        }
        if extra:
            runs["exact"] = {"per_trial": {"success": success[0]}}
        return {"runs": runs}

    a = doc(("1110110", "0010011"), [0.2, 0.0, 0.0], [1.5, 0.0, 0.0], extra=True)
    b = doc(("1011", "0011"), [0.0, 3.0, 0.1], [0.0, 1.0, 0.5])
    pooled = pool_pairs.pool_runs([a, b])
    assert list(pooled) == ["tof", "blind"]  # 'exact' is in one file only
    assert pooled["tof"]["per_trial"]["success"] == "11101101011"
    assert pooled["blind"]["per_trial"]["first_round_obstacle_impulse_ns"] == [
        1.5, 0.0, 0.0, 0.0, 1.0, 0.5
    ]  # fmt: skip
    text = table1._paired_table(pooled)
    assert "only tof 4, only blind 1 (two-sided sign test on the 5 that differ: p = 0.375)" in text
    assert "first round's push (N s): of the 3 trials where either touched one" in text
    assert "pushed less in 2, more in 1" in text
    paths = []
    for i, d in enumerate((a, b)):
        paths.append(tmp_path / f"s{i}.json")
        paths[-1].write_text(json.dumps(d))
    pool_pairs.main(tuple(paths))
    out = capsys.readouterr().out
    assert "pooled 2 files: tof 11 trials, blind 11 trials" in out and "p = 0.375" in out
    with pytest.raises(ValueError, match="no Table I JSON"):
        pool_pairs.pool_runs([])
    with pytest.raises(ValueError, match="'runs'"):
        pool_pairs.pool_runs([a, {"total": {}}])
    bad = doc(("1", "0"), [0.0], [0.0])
    bad["runs"]["tof"]["per_trial"]["success"] = [1]
    with pytest.raises(ValueError, match="'success' is of different kinds"):
        pool_pairs.pool_runs([a, bad])
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(SystemExit, match="cannot read Table I JSON .*broken.json"):
        pool_pairs.main((tmp_path / "broken.json",))


def test_diagnose_like_table1_runs_the_trials_table1_runs(tmp_path: Path, monkeypatch):
    """``diagnose.py --like-table1`` explains a Table I run's own trials only if it calls
    ``run_trials`` as ``table1.py`` does with the same ``--trials --seed --p-hidden --param``
    (one stream of worlds for all 15 objects: any option that differs changes every trial after
    it). Both scripts' calls are recorded (the simulation replaced by a one-trial result) and the
    options ``run_trials`` would resolve from each compared: the same but diagnose's recording."""
    import jax
    import numpy as np

    import sim
    from benchmarks import diagnose

    calls = []

    def fake_run_trials(objects, trials, **kw):
        calls.append((objects, trials, kw))
        return _one_lifted_sponge()

    monkeypatch.setattr(sim, "run_trials", fake_run_trials)
    param = ("contact.target_margin=0.07", "control.repel_margin=0.06")
    world = dataclasses.replace(table1.TABLE1.world, p_hidden=0.7)
    config = dataclasses.replace(table1.TABLE1, world=world)
    table1.main(trials=3, seed=5, config=config, param=param, json=tmp_path / "t.json")
    diagnose.diagnose(
        diagnose.Args(
            like_table1=True,
            objects=("Nivea shower gel",),
            trials=3,
            seed=5,
            p_hidden=0.7,
            param=param,
        )
    )
    (obj_t, n_t, kw_t), (obj_d, n_d, kw_d) = calls
    assert (obj_t, n_t, kw_t["seed"]) == (obj_d, n_d, kw_d["seed"]) == ("table1", 3, 5)
    c_t, c_d = kw_t["config"], kw_d["config"]
    assert c_d.episode.record is True and callable(kw_d["on_round"])
    assert c_t.rounds == c_d.rounds == 2
    assert (c_t.remember_contacts, c_t.task, c_t.vectorize) == (
        c_d.remember_contacts,
        c_d.task,
        c_d.vectorize,
    )
    assert c_t.world == c_d.world and c_t.world.p_hidden == pytest.approx(0.7)
    assert c_t.camera == c_d.camera
    assert kw_t.get("batch_size") == kw_d.get("batch_size")
    # the same episode but for the recording, and the hold: table1.py's in 1/120 s steps, the
    # recorded one in 1/240 s
    assert dataclasses.replace(c_t.episode, record=True) == c_d.episode
    assert c_d.episode.hand.tip_condim == 4  # Table I's fingertips
    hold = lambda c: c.params.grip.hold_step_factor  # noqa: E731
    assert (hold(c_t), hold(c_d)) == (2, 1)
    p_t = c_t.params.replace(**{"grip.hold_step_factor": 1})
    for a, b in zip(jax.tree.leaves(p_t), jax.tree.leaves(c_d.params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert c_d.params.contact.target_margin == pytest.approx(0.07)
    assert float(c_d.params.control.repel_margin) == pytest.approx(0.06)


def _one_lifted_sponge():
    """A one-trial ``sim.TrialResults`` (a Sponge lifted at the first attempt): what the tests'
    stand-ins for ``sim.run_trials`` return."""
    import numpy as np

    import sim

    return sim.TrialResults(
        object=["Sponge"],
        size_m=[(0.09, 0.06, 0.04)],
        success=np.array([True]),
        attempts=np.ones(1, int),
        first_attempt_success=np.array([True]),
        collisions=np.zeros(1, int),
        finger_collisions=np.zeros((1, 3), int),
        final_height=np.full(1, 0.1),
        reached=np.array([True]),
        unreachable=np.array([False]),
        finite=np.ones(1, bool),
        contact_points=np.full((1, 3, 3), np.nan),
        retry=True,
        seed=0,
        wall_time_s=0.0,
        device="cpu",
        perceived=np.array([True]),
        object_qpos=np.array([[0.5, 0.0, 0.8, 1.0, 0.0, 0.0, 0.0]]),
        held_up=np.array([True]),
    )


def test_cpu_facts_read_the_first_processor_of_proc_cpuinfo():
    """``benchmarks.common.cpu_facts`` on hand-written ``/proc/cpuinfo`` texts: the first
    processor's model name, family, model and widest vector instructions; a second processor's
    block is not read; missing or non-numeric fields are left out, not guessed."""
    from benchmarks.common import cpu_facts, hardware_name

    text = (
        "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 26\nmodel\t\t: 2\n"
        "model name\t: AMD EPYC\nflags\t\t: fpu sse sse2 avx avx2 avx512f avx512bw\n\n"
        "processor\t: 1\ncpu family\t: 25\nmodel name\t: Other\nflags\t\t: sse2\n"
    )
    facts = cpu_facts(text)
    assert facts == dict(cpu="AMD EPYC", cpu_family=26, cpu_model=2, simd="AVX-512")
    info = dict(platform="cpu", kind="cpu", cpu_count=2, **facts)
    assert hardware_name(info) == "AMD EPYC (2 cores, family 26 model 2, AVX-512)"
    assert cpu_facts("model name : Some CPU\nflags : sse sse2 avx avx2\n") == dict(
        cpu="Some CPU", simd="AVX2"
    )
    assert cpu_facts("cpu family : ?\nmodel : x\n") == {}
    assert cpu_facts("") == {}
    assert hardware_name(dict(platform="cpu", kind="cpu", cpu="X", cpu_count=4)) == "X (4 cores)"
    assert hardware_name(dict(platform="gpu", kind="NVIDIA H100 80GB HBM3")) == (
        "NVIDIA H100 80GB HBM3"
    )


def test_sim_versions_name_what_is_installed():
    """``benchmarks.common.sim_versions`` against the modules' own ``__version__``; the MJX
    package by its distribution name."""
    import jax
    import mujoco
    import numpy

    from benchmarks.common import sim_versions

    v = sim_versions()
    assert set(v) == {"jax", "jaxlib", "mujoco", "mujoco_mjx", "numpy"}
    assert (v["jax"], v["mujoco"], v["numpy"]) == (
        jax.__version__,
        mujoco.__version__,
        numpy.__version__,
    )
    assert v["jaxlib"] != "missing" and v["mujoco_mjx"] != "missing"


def _table1_doc(seed, runs):
    """A table1.py JSON as it writes one: ``runs`` {label: (successes, first, nivea or None)}
    over 15 trials (the Nivea's 2 of them)."""
    out = {}
    for label, (succ, first, nivea) in runs.items():
        objects = [{"name": "Milk carton", "trials": 13, "successes": succ - (nivea or 0)}]
        if nivea is not None:
            objects.append({"name": "Nivea shower gel", "trials": 2, "successes": nivea})
        out[label] = {
            "objects": objects,
            "total": {"trials": 15, "successes": succ, "first_attempt_successes": first},
        }
    return {"seed": seed, "hardware": "test CPU", "date": "2026-12-19 08:00 UTC", "runs": out}


def test_summary_sums_the_files_per_run_and_checks_the_targets(tmp_path: Path, capsys):
    a = _table1_doc(1, {"tof": (15, 14, 2), "blind": (13, 13, 1)})
    b = _table1_doc(2, {"tof": (14, 13, 1)})  # no blind run in this file
    s = summary.summarize([("a.json", a), ("b.json", b)])
    # by hand: closed loop 29/30 lifted, 27/30 first, the Nivea 3/4; blind one file, 13/15
    tof, blind = s["totals"]["tof"], s["totals"]["blind"]
    assert (tof["files"], tof["trials"], tof["successes"]) == (2, 30, 29)
    assert (tof["first_attempt_successes"], tof["nivea"]) == (27, [3, 4])
    assert (blind["files"], blind["trials"], blind["successes"], blind["nivea"]) == (
        1,
        15,
        13,
        [1, 2],
    )
    assert [(r["file"], r["label"]) for r in s["rows"]] == [
        ("a.json", "tof"),
        ("a.json", "blind"),
        ("b.json", "tof"),
    ]
    t = s["targets"]
    assert t["overall"]["met"] and t["first_attempt"]["met"]  # 96.7% >= 95, 90% >= 88
    assert t["nivea"]["rate"] == pytest.approx(0.75) and not t["nivea"]["met"]  # not above 75%
    # 95% exactly is met (at least), 88% exactly too
    edge = _table1_doc(3, {"tof": (19, 0, None)})
    edge["runs"]["tof"]["total"].update(trials=20, first_attempt_successes=0)
    e = summary.summarize([("e.json", edge)])["targets"]
    assert e["overall"]["met"] and not e["first_attempt"]["met"] and "nivea" not in e
    paths = []
    for name, doc in (("a.json", a), ("b.json", b)):
        paths.append(tmp_path / name)
        paths[-1].write_text(json.dumps(doc))
    summary.main(
        tuple(paths), json_path=tmp_path / "s.json", plot_path=tmp_path / "p.png", per_object=True
    )
    text = capsys.readouterr().out
    # the objects pooled: the Nivea 2 + 1 of 4 beside the paper's 1/8; first attempts not given
    assert "| Nivea shower gel | 1/8 | 3/4 (75.0%) | 0/4 (0.0%) | 1/2 (50.0%) |" in text
    assert "| Milk carton | | 26/26 (100.0%) |" in text.replace("|  |", "| |")
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (
        "| **total, 2 files** | | | | **tof** | **29/30 (96.7%)** | **27/30 (90.0%)** | **3/4** |"
        in text
    )
    assert "| **total, 1 file** | | | | **blind** |" in text
    assert "the Nivea gel 75.0% (> 75%: NOT met)" in text
    assert json.loads((tmp_path / "s.json").read_text())["totals"]["tof"]["successes"] == 29
    with pytest.raises(ValueError, match="no Table I JSON"):
        summary.summarize([])
    with pytest.raises(ValueError, match="x.json: not a table1.py JSON"):
        summary.summarize([("x.json", {"total": {}})])
    with pytest.raises(ValueError, match="run 'tof' has no total"):
        summary.summarize([("y.json", {"runs": {"tof": {"objects": []}}})])
    with pytest.raises(SystemExit, match="cannot read Table I JSON"):
        summary.main((tmp_path / "missing.json",))


def test_clutter_removal_summarizes_the_seeds_beside_the_anchors():
    """GSR and DR per seed from its counts, then their mean and population standard deviation
    over the seeds (by hand: 50% and 75%, 100% and 50%), in a table under the GIGA paper's
    rows."""
    from benchmarks import clutter_removal

    totals = [
        dict(gsr=2 / 4, dr=2 / 2, grasps=4, successes=2, objects=2),
        dict(gsr=3 / 4, dr=3 / 6, grasps=4, successes=3, objects=6),
    ]
    s = clutter_removal.summarize(totals)
    assert s["gsr_mean"] == pytest.approx(62.5) and s["gsr_std"] == pytest.approx(12.5)
    assert s["dr_mean"] == pytest.approx(75.0) and s["dr_std"] == pytest.approx(25.0)
    assert (s["grasps"], s["successes"], s["objects"], s["seeds"]) == (8, 5, 8, 2)
    lines = clutter_removal.table("packed", s, "ours")
    assert lines[2].startswith("| GPD | 35.4 | 30.7 |") and lines[3].startswith("| VGN | 74.5 |")
    assert lines[-1].startswith("| ours | 62.5 ± 12.5 | 75.0 ± 25.0 |")


def test_clutter_removal_writes_each_seed_beside_the_anchors(tmp_path: Path, monkeypatch, capsys):
    """``clutter_removal.py``'s main over two seeds of a stand-in for ``sim.clutter_removal``
    (its results made by hand): the run it asks for (Table I's numbers and hand, the options
    given), each seed's line, the JSON's summary of the two (2/3 and 1/1 grasps: GSR 66.7 and
    100, mean 83.3), and the markdown beside it."""
    import sim.removal
    from benchmarks import clutter_removal
    from sim.removal import RemovalResults

    asked = []

    def fake_removal(rounds, seed, objects, options, config, peer, devices):
        asked.append((rounds, seed, options, config, peer))
        ok = [True, False, True] if seed == 3 else [True]
        grasps = [
            dict(
                round=0,
                step=k,
                object=k,
                name="Tape roll",
                success=v,
                reason="" if v else "dropped",
            )
            for k, v in enumerate(ok)
        ]
        return RemovalResults(
            objects=[["Tape roll"] * 4],
            status=[["cleared"] * 2 + ["on"] * 2],
            grasps=grasps,
            end=["failures"],
            seed=seed,
            wall_time_s=1.5,
            device="cpu",
            timings={"planning_per_scene_mean": 0.004},
        )

    monkeypatch.setattr(sim.removal, "clutter_removal", fake_removal)
    out = tmp_path / "removal.json"
    clutter_removal.main(
        rounds=2, seeds=(3, 4), objects=("Tape roll",), objects_per_round=4, json=out, hold_time=1.0
    )
    said = capsys.readouterr().out
    assert "seed 3: GSR 66.7% (2/3), DR 50.0% of 4 objects" in said and "planning 4 ms" in said
    assert "seed 4: GSR 100.0% (1/1)" in said
    (rounds, seed, options, config, peer), _ = asked
    assert (rounds, seed, options.objects_per_round, peer) == (2, 3, 4, None)
    assert config.episode.hand.tip_condim == 4 and config.episode.hold_time == 1.0
    assert config.params.grip.preshape is True  # Table I's numbers
    doc = json.loads(out.read_text())
    assert doc["summary"]["gsr_mean"] == pytest.approx(250 / 3) and len(doc["runs"]) == 2
    md = out.with_suffix(".md").read_text()
    assert "2 seed(s) x 2 rounds of up to 4 objects from Tape roll" in md
    assert "| gaussgrasp (pinch3, Tape roll) | 83.3 ± 16.7 |" in md


def test_a_script_keeps_the_compilation_cache_it_finds(tmp_path: Path):
    """``benchmarks.common.compilation_cache``: inside the tests (whose conftest set a cache) a
    script's ``main`` keeps that cache, so the tests after it still read and write the same
    folder; a script run alone with none set uses ``.jax_cache`` in the checkout, and one run with
    ``$JAX_COMPILATION_CACHE_DIR`` uses that."""
    import os
    import subprocess
    import sys

    import jax

    from benchmarks.common import compilation_cache

    before = jax.config.jax_compilation_cache_dir
    assert before  # tests/conftest.py set it
    assert compilation_cache() == Path(before)
    assert jax.config.jax_compilation_cache_dir == before
    root = Path(__file__).resolve().parents[1]
    code = "from benchmarks.common import compilation_cache; print(compilation_cache())"
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["JAX_PLATFORMS"] = "cpu"
    for extra, want in (
        ({}, root / ".jax_cache"),
        ({"JAX_COMPILATION_CACHE_DIR": str(tmp_path)}, tmp_path),
    ):
        r = subprocess.run(
            [sys.executable, "-c", code], cwd=root, env={**env, **extra},
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr[-2000:]
        assert Path(r.stdout.strip().splitlines()[-1]) == want
