import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import gaussgrasp as gg
from sim.models import LWR4, HandDims, arm_hand_model, hand_model_from_sites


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


def test_arm_has_the_lwr4_link_lengths():
    model = arm_hand_model(base_pos=(0.0, 0.0, 0.0))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    arm = LWR4()
    reach = arm.shoulder + arm.upper_arm + arm.forearm + arm.flange + arm.palm_offset
    np.testing.assert_allclose(data.site("P0").xpos, [0.0, 0.0, reach], atol=1e-9)
    assert model.nu == 13 and model.nsensor == 6  # 7 arm + 6 finger actuators, finger torques


def test_mjx_rollout_matches_mujoco_c():
    model = arm_hand_model()
    ctrl = np.zeros(model.nu)
    ctrl[:7] = [0.3, 0.5, 0.0, -1.0, 0.0, 0.8, 0.2]
    ctrl[7:] = 0.5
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
    np.testing.assert_allclose(out[:, model.nq :], ref[:, model.nq :], atol=2e-3)  # finger torques
    assert np.all(np.isfinite(out))


@pytest.mark.parametrize("bad", [dict(palm_width=-0.1)])
def test_bad_hand_dims(bad):
    with pytest.raises(ValueError, match="palm_width"):
        HandDims(**bad).hand_model()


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
