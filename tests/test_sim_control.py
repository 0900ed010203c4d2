"""sim.control against MuJoCo C (kinematics, Jacobian), SciPy (rotation vectors) and the
defining properties of the vector field and damped least squares."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gaussgrasp.hand import hand_rotation
from sim import control
from sim.models import arm_hand_model


@pytest.fixture(scope="module")
def model():
    return arm_hand_model()


@pytest.fixture(scope="module")
def kin(model):
    return control.ArmKinematics.from_model(model)


def test_forward_kinematics_and_jacobian_match_mujoco(model, kin):
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    hid, sid = model.body("hand").id, model.site("P0").id
    fk = jax.jit(lambda q: control.forward_kinematics(kin, q))
    for _ in range(5):
        q = rng.uniform(-2.0, 2.0, 7)
        data.qpos[:7] = q
        mujoco.mj_forward(model, data)
        p, R, anchors, axes = fk(jnp.asarray(q, jnp.float32))
        np.testing.assert_allclose(p, data.site_xpos[sid], atol=1e-5)
        np.testing.assert_allclose(R, data.xmat[hid].reshape(3, 3), atol=1e-5)
        jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jp, jr, sid)
        J = control.jacobian(p, anchors, axes)
        np.testing.assert_allclose(J, np.vstack([jp, jr])[:, :7], atol=1e-5)


def test_joint_limits_are_radians_from_the_model(kin):
    np.testing.assert_allclose(
        kin.limits[:, 1], np.radians([170, 120, 170, 120, 170, 120, 170]), rtol=1e-4
    )


@pytest.mark.parametrize("angle", [0.01, 0.3, 1.0])
def test_orientation_error_is_the_rotation_vector_for_small_angles(angle):
    rng = np.random.default_rng(1)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R = Rotation.random(random_state=2).as_matrix()
    Rg = Rotation.from_rotvec(angle * axis).as_matrix() @ R
    e = np.asarray(
        control.orientation_error(jnp.asarray(Rg, jnp.float32), jnp.asarray(R, jnp.float32))
    )
    # 2 v of the error quaternion (w > 0) = axis * 2 sin(angle / 2) (SciPy's rotation vector's
    # direction, and its length to first order)
    np.testing.assert_allclose(e, axis * 2 * np.sin(angle / 2), atol=2e-6)
    rv = Rotation.from_matrix(Rg @ R.T).as_rotvec()
    np.testing.assert_allclose(e / np.linalg.norm(e), rv / np.linalg.norm(rv), atol=1e-5)
    half_turn = jnp.asarray(np.diag([1.0, -1.0, -1.0]), jnp.float32)
    assert np.all(np.isfinite(np.asarray(control.orientation_error(half_turn, jnp.eye(3)))))


def test_dls_without_damping_is_the_least_squares_step(model, kin):
    q = jnp.asarray([1.2, 0.5, 0.2, -1.5, 0.3, 1.0, -0.4], jnp.float32)
    twist = jnp.asarray([0.05, -0.02, 0.03, 0.1, 0.0, -0.2], jnp.float32)
    params = control.ControlParams.create(damping=0.0, limit_gain=0.0)
    dq = control.dls_velocity(kin, q, twist, params)
    p, _, a, ax = control.forward_kinematics(kin, q)
    J = np.asarray(control.jacobian(p, a, ax), np.float64)
    np.testing.assert_allclose(J @ np.asarray(dq), np.asarray(twist), atol=1e-4)
    np.testing.assert_allclose(dq, np.linalg.pinv(J) @ np.asarray(twist), atol=1e-3)
    # the null-space term never changes the hand's twist
    with_limits = control.dls_velocity(
        kin, q, twist, control.ControlParams.create(damping=0.0, limit_gain=2.0)
    )
    np.testing.assert_allclose(J @ np.asarray(with_limits), np.asarray(twist), atol=1e-3)


def test_ik_reaches_poses_of_random_configurations(kin):
    rng = np.random.default_rng(3)
    params = control.ControlParams.create()
    q_start = jnp.asarray([1.3, 0.3, 0.2, -1.6, 0.0, 1.0, 0.0], jnp.float32)
    ik = jax.jit(lambda p, R: control.solve_ik(kin, q_start, p, R, params, 80))
    reached = 0
    for _ in range(10):
        q_true = q_start + jnp.asarray(rng.uniform(-0.4, 0.4, 7), jnp.float32)
        p, R, _, _ = control.forward_kinematics(kin, q_true)
        q, ep, er = ik(p, R)
        reached += (float(ep) < 1e-3) & (float(er) < 1e-3)
        assert np.all(np.asarray(q) >= np.asarray(kin.limits[:, 0]) - 1e-6)
    assert reached == 10
    # a pose 3 m away is reported unreachable, not solved
    _, ep, _ = ik(jnp.asarray([3.0, 0.0, 1.0]), hand_rotation(jnp.float32(0.0), jnp.float32(0.0)))
    assert float(ep) > 1.0


def test_vector_field_attracts_and_repels():
    params = control.ControlParams.create(max_speed=10.0)
    none = (jnp.zeros((1, 3)), jnp.eye(3)[None], jnp.zeros(1))
    p, goal = jnp.asarray([0.0, 0.0, 1.0]), jnp.asarray([0.1, 0.0, 1.0])
    v = control.vector_field(p, goal, jnp.float32(0.5), jnp.float32(0.0), *none, params)
    np.testing.assert_allclose(v, [params.pos_gain * 0.1, 0.0, 0.0], rtol=1e-5)
    # table: the lowest hand point 2 mm above the table pushes up
    v = control.vector_field(p, p, jnp.float32(0.002), jnp.float32(0.0), *none, params)
    assert float(v[2]) > 0 and abs(float(v[0])) < 1e-6
    # an obstacle Gaussian (sigma 2 cm) 3 cm to the +x side pushes toward -x; 20 cm away: nothing
    prec = jnp.eye(3)[None] / 0.02**2
    on = jnp.ones(1)
    push = control.repulsion(p, (p + jnp.asarray([0.03, 0, 0]))[None], prec, on, params)
    assert float(push[0]) < 0 and abs(float(push[1])) < 1e-6
    far = control.repulsion(p, (p + jnp.asarray([0.2, 0, 0]))[None], prec, on, params)
    np.testing.assert_array_equal(np.asarray(far), 0.0)
    off = control.repulsion(p, (p + jnp.asarray([0.03, 0, 0]))[None], prec, jnp.zeros(1), params)
    np.testing.assert_array_equal(np.asarray(off), 0.0)


def test_control_params_reject_bad_values():
    with pytest.raises(ValueError, match="damping"):
        control.ControlParams.create(damping=float("nan"))
    with pytest.raises(ValueError, match="max_speed"):
        control.ControlParams.create(max_speed=-1.0)


def test_the_pinch_torque_follows_the_perceived_targets_size():
    """``GripParams.torque_per_litre``: a Gaussian of a solid box ``w x d x h`` holds ``w d h``
    litres (its box, ``sqrt(12)^3 sqrt(det cov)``), so the closing torque is that many litres
    times the rate, within ``min_torque`` and ``torque``; 0: ``torque`` for every size."""
    from gaussgrasp.objects import solid_covariance
    from sim.episode import GripParams
    from sim.episode.step import grip_torque

    g = GripParams(torque=0.5, torque_per_litre=1.0, min_torque=0.1)
    for dims, want in (
        ((0.04, 0.04, 0.04), 0.1),
        ((0.06, 0.06, 0.04), 0.144),
        ((0.22, 0.12, 0.17), 0.5),
    ):
        cov = jnp.asarray(solid_covariance("box", dims), jnp.float32)
        assert float(grip_torque(cov, g)) == pytest.approx(want, rel=1e-4)
    cov = jnp.asarray(solid_covariance("box", (0.1, 0.1, 0.2)), jnp.float32)  # 2 litres
    assert float(grip_torque(cov, GripParams(torque=0.5))) == pytest.approx(0.5)
    assert float(grip_torque(cov, GripParams(torque=3.0, torque_per_litre=1.0))) == pytest.approx(
        2.0, rel=1e-4
    )
    with pytest.raises(ValueError, match="torque_per_litre"):
        GripParams(torque_per_litre=-1.0)


def test_preshape_opens_the_fingertips_past_the_believed_width():
    """``GripParams.preshape``: the base joints open just enough that each fingertip (MuJoCo C's
    forward kinematics of the hand at those joints) clears the believed target's 2-sigma
    half-width across the hand's opening by the margin; none for a narrow target, at most
    ``max_preshape``, and none without the flag or on a parallel jaw."""
    from types import SimpleNamespace

    from sim.episode import EpisodeConfig, GripParams
    from sim.episode.step import preshape
    from sim.models import HandDims

    hand = HandDims()
    model = arm_hand_model(hand=hand)
    rig = SimpleNamespace(gripper=hand)
    turn = Rotation.from_euler("z", 90, degrees=True).as_matrix()  # the opening along world y
    g = GripParams(preshape=True, preshape_margin=0.01)
    p = SimpleNamespace(grip=g)
    d = mujoco.MjData(model)
    qadr = [model.jnt_qposadr[model.joint(j).id] for j in hand.joints]
    for half_width in (0.04, 0.06, 0.08):
        std = half_width / 2
        cov = jnp.diag(jnp.array([0.01**2, std**2, 0.05**2], jnp.float32))
        s = SimpleNamespace(
            R_grasp=jnp.asarray(turn, jnp.float32),
            scene=SimpleNamespace(target=SimpleNamespace(cov=cov)),
        )
        q = np.asarray(preshape(s, p, rig))
        assert np.all(q[1::2] == 0.0) and np.all(q[::2] <= 0.0)
        d.qpos[:] = 0.0
        d.qpos[qadr] = q
        mujoco.mj_forward(model, d)
        R, p0 = d.site("P0").xmat.reshape(3, 3), d.site("P0").xpos
        tips = [(R.T @ (d.site(t).xpos - p0))[0] for t in hand.tip_sites]
        clear = min(abs(x) for x in tips) - hand.phalanx_radius
        if half_width + 0.01 <= hand.tip_opening / 2 - hand.phalanx_radius:
            assert np.all(q == 0.0)  # narrow: straight
        elif -q[0] < g.max_preshape:
            assert clear == pytest.approx(half_width + 0.01, abs=2e-3)
        else:
            assert -q[0] == pytest.approx(g.max_preshape)
            assert clear < half_width + 0.01
    assert np.all(np.asarray(preshape(s, SimpleNamespace(grip=GripParams()), rig)) == 0.0)
    jaw = SimpleNamespace(gripper=EpisodeConfig(gripper="parallel").gripper_dims())
    assert np.all(np.asarray(preshape(s, p, jaw)) == 0.0)


def test_the_hand_opening_for_the_preshape_is_not_felt():
    """The pre-shape's opening (``sim.episode.step.opening``, driven step by step in MuJoCo C
    with its targets fed back as the last step's) reaches the opened hand and keeps every
    finger's filtered joint torque below the collision threshold; the same opening as one step
    would be felt (0.25 N m), which the ramp exists to prevent."""
    from types import SimpleNamespace

    from sim.episode import GripParams, SensingParams
    from sim.episode.step import opening, preshape
    from sim.models import HandDims

    hand = HandDims()
    model = arm_hand_model(hand=hand)
    dt = model.opt.timestep
    sn = SensingParams()
    turn = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    cov = jnp.diag(jnp.array([0.01**2, 0.06**2, 0.05**2], jnp.float32))  # 12 cm across
    rig = SimpleNamespace(gripper=hand, finger_qadr=np.arange(6), dt=dt)
    fingers = [model.actuator(j).id for j in hand.joints]

    def peak_torque(ramp: bool) -> tuple[float, np.ndarray, np.ndarray]:
        p = SimpleNamespace(grip=GripParams(preshape=True, preshape_rate=0.2 if ramp else 1e6))
        d = mujoco.MjData(model)
        mujoco.mj_forward(model, d)
        d.ctrl[:7] = d.qpos[:7]
        filt, peak, a = np.zeros(6), 0.0, dt / (sn.filter_tau + dt)
        for _ in range(int(2.0 / dt)):
            s = SimpleNamespace(
                R_grasp=jnp.asarray(turn, jnp.float32),
                scene=SimpleNamespace(target=SimpleNamespace(cov=cov)),
                d=SimpleNamespace(ctrl=jnp.asarray(d.ctrl, jnp.float32)),
            )
            d.ctrl[fingers] = np.asarray(opening(s, p, rig))
            mujoco.mj_step(model, d)
            filt += a * (d.sensordata[:6] - filt)
            peak = max(peak, float(np.max(np.abs(filt))))
        return peak, np.asarray(d.ctrl[fingers]), np.asarray(preshape(s, p, rig))

    peak, reached, target = peak_torque(ramp=True)
    assert target[0] < -0.2  # a wide target: the base joints open far
    np.testing.assert_allclose(reached, target, atol=1e-6)
    assert peak < 0.75 * sn.torque_threshold
    step_peak, _, _ = peak_torque(ramp=False)
    assert step_peak > 5 * sn.torque_threshold
