import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import gaussgrasp as gg
from sim.episode import EpisodeConfig
from sim.models import LWR4, HandDims, ParallelJawDims, arm_hand_model, hand_model_from_sites


def test_hand_sites_are_the_planners_hand_points():
    model = arm_hand_model()
    np.testing.assert_allclose(
        np.asarray(hand_model_from_sites(model).points),
        np.asarray(gg.HandModel.default().points),
        atol=1e-6,
    )
    wide = HandDims(tip_opening=0.14)
    np.testing.assert_allclose(
        np.asarray(hand_model_from_sites(arm_hand_model(hand=wide), wide).points),
        np.asarray(wide.hand_model().points),
        atol=1e-6,
    )


def test_parallel_jaw_sites_are_the_planners_parallel_jaw_points():
    for jaw in (ParallelJawDims(), ParallelJawDims(opening=0.06, finger_depth=0.04)):
        model = arm_hand_model(hand=jaw)
        hand = hand_model_from_sites(model, jaw)
        ref = gg.HandModel.parallel_jaw(jaw.opening, jaw.finger_depth, jaw.pad_width)
        np.testing.assert_allclose(np.asarray(hand.points), np.asarray(ref.points), atol=1e-6)
        # the closed loop's charge (ParallelJawDims.charge_scale, 8), or the preset's with None
        assert float(hand.charge_scale) == pytest.approx(8.0)
        preset = dataclasses.replace(jaw, charge_scale=None).hand_model()
        assert float(preset.charge_scale) == pytest.approx(float(ref.charge_scale))
        assert model.nu == 9 and model.nsensordata == 6  # 7 arm + 2 jaw servos, 2 x 3 forces
        # the jaws' inner faces are the opening apart (MuJoCo C's distance between them)
        left, right = model.geom("jaw_left_pad0").id, model.geom("jaw_right_pad0").id
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        gap = mujoco.mj_geomDistance(model, data, left, right, 1.0, None)
        assert gap == pytest.approx(jaw.opening, abs=1e-6)


def test_a_jaws_force_sensor_reads_what_pushes_it():
    """``sim.episode.contact.sensor_channels``: each jaw's force sensor less its weight is the
    force that pushes it (here an applied force, held in MuJoCo C until at rest), in both start
    configurations of the arm; each jaw's number is its magnitude times the jaw's depth."""
    from sim.episode import EpisodeConfig
    from sim.episode.contact import finger_torque, sensor_channels
    from sim.episode.rig import Rig

    jaw = ParallelJawDims()
    model = arm_hand_model(hand=jaw)
    rig = Rig.from_model(model, EpisodeConfig(gripper="parallel"))
    push = {"jaw_left": [0.0, 0.0, 2.0], "jaw_right": [1.5, 0.5, 0.0]}
    for q in rig.q_starts:
        data = mujoco.MjData(model)
        data.qpos[:7], data.ctrl[:7] = q, q
        data.qpos[rig.obj_qadr : rig.obj_qadr + 3] = [5.0, 0.0, 1.0]  # out of the way
        for name, f in push.items():
            data.xfrc_applied[model.body(name).id, :3] = f
        for _ in range(480):
            mujoco.mj_step(model, data)
        ch = np.asarray(sensor_channels(data, rig)).reshape(2, 3)
        np.testing.assert_allclose(ch, -np.array(list(push.values())), atol=1e-4)
        np.testing.assert_allclose(
            np.asarray(finger_torque(ch.reshape(6), rig.gripper)),
            [0.05 * np.linalg.norm(f) for f in push.values()],
            rtol=1e-4,
        )
        data.xfrc_applied[:] = 0.0
        for _ in range(240):
            mujoco.mj_step(model, data)
        assert np.abs(np.asarray(sensor_channels(data, rig))).max() < 1e-3  # at rest: nothing


def test_arm_has_the_lwr4_link_lengths():
    model = arm_hand_model(base_pos=(0.0, 0.0, 0.0))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    arm = LWR4()
    reach = arm.shoulder + arm.upper_arm + arm.forearm + arm.flange + arm.palm_offset
    np.testing.assert_allclose(data.site("P0").xpos, [0.0, 0.0, reach], atol=1e-9)
    assert model.nu == 13 and model.nsensor == 6  # 7 arm + 6 finger actuators, finger torques


@pytest.mark.parametrize("hand", [HandDims(), ParallelJawDims()], ids=["pinch3", "parallel"])
def test_mjx_rollout_matches_mujoco_c(hand):
    model = arm_hand_model(hand=hand)
    ctrl = np.zeros(model.nu)
    ctrl[:7] = [0.3, 0.5, 0.0, -1.0, 0.0, 0.8, 0.2]
    ctrl[7:] = 0.5 if hand.kind == "pinch3" else 0.02  # radians; metres of the jaws' travel
    data = mujoco.MjData(model)
    ref = []
    for _ in range(120):
        data.ctrl[:] = ctrl
        mujoco.mj_step(model, data)
        ref.append(np.concatenate([data.qpos, data.sensordata]))
    mx = mjx.put_model(model)

    def step(d, _):
        d = mjx.step(mx, d.replace(ctrl=jnp.asarray(ctrl, jnp.float32)))
        return d, jnp.concatenate([d.qpos, d.sensordata])

    with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
        _, out = jax.jit(lambda d: jax.lax.scan(step, d, None, length=120))(mjx.make_data(mx))
    out, ref = np.asarray(out), np.array(ref)
    assert np.abs(out[:, : model.nq] - ref[:, : model.nq]).max() < 1e-3
    # finger torques (N m) or the jaws' forces (N: weight and inertia)
    np.testing.assert_allclose(out[:, model.nq :], ref[:, model.nq :], atol=2e-3)
    assert np.all(np.isfinite(out))


@pytest.mark.parametrize("bad", [dict(palm_width=-0.1)])
def test_bad_hand_dims(bad):
    with pytest.raises(ValueError, match="palm_width"):
        HandDims(**bad).hand_model()


def test_fingertips_contact_dimensionality_reaches_the_model():
    """``HandDims.tip_condim`` sets the distal phalanges' condim (only theirs), through the
    episode's config into the model the executors build; a condim the model cannot take is
    refused by name."""
    hand = EpisodeConfig(hand=HandDims(tip_condim=4)).gripper_dims()
    model = arm_hand_model(hand=hand)
    distal = {model.geom(f"{f}_distal").id for f in HandDims.fingers}
    assert {int(model.geom_condim[g]) for g in distal} == {4}
    assert {int(model.geom_condim[g]) for g in range(model.ngeom) if g not in distal} == {3}
    mjx_model = mjx.put_model(model)  # MJX takes the mixed condims
    assert sorted(set(np.asarray(mjx_model.geom_condim).tolist())) == [3, 4]
    for bad in (1, 2, 4.0, True):
        with pytest.raises(ValueError, match="tip_condim"):
            HandDims(tip_condim=bad)
    with pytest.raises(TypeError, match="hand must be a sim.grippers.HandDims"):
        EpisodeConfig(hand=ParallelJawDims())


def test_importing_sim_prints_nothing():
    """MJX prints a notice on standard output when the optional Warp backend is absent; sim
    imports it without that notice (sim._mjx), and keeps any other line it prints."""
    import subprocess
    import sys

    from sim._mjx import _is_warp_absent_notice

    res = subprocess.run(
        [sys.executable, "-c", "import sim, gaussgrasp; from mujoco import mjx; mjx.Model"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout == ""
    assert _is_warp_absent_notice("Failed to import warp: No module named 'warp'")
    assert _is_warp_absent_notice("Failed to import mujoco_warp: No module named 'warp'")
    assert not _is_warp_absent_notice("Failed to import warp: CUDA driver version is too old")
