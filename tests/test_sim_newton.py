"""sim.newton: MJX's Newton step with elliptic cones summed per contact block, against MJX's own
dense rows x rows form (the same Hessian, another order of summation) and against MuJoCo C."""

import jax
import mujoco
import numpy as np
import pytest

import sim  # noqa: F401  (registers sim.newton)
from sim import newton
from sim._mjx import mjx

# sliding bodies (their friction in the cone's middle zone) with contacts of condim 3, 4 and 6
_SLIDE = """<mujoco><option cone="elliptic" solver="Newton" impratio="5" iterations="8"
  ls_iterations="8" timestep="0.004"/>
<worldbody>
<geom name="floor" type="plane" size="2 2 0.01" friction="0.8 0.01 0.001"/>
<body name="box" pos="0 0 0.049"><freejoint/><geom type="box" size="0.05 0.04 0.05"/></body>
<body name="cyl" pos="0.3 0 0.054"><freejoint/>
  <geom type="cylinder" size="0.035 0.055" condim="4"/></body>
<body name="ball" pos="-0.3 0 0.039"><freejoint/><geom type="sphere" size="0.04" condim="6"/></body>
<body name="top" pos="0 0 0.128"><freejoint/><geom type="box" size="0.03 0.03 0.03"/></body>
</worldbody></mujoco>"""


def _state(m):
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for b in ("box", "cyl", "ball", "top"):
        adr = m.jnt_dofadr[m.body(b).jntadr[0]]
        d.qvel[adr : adr + 2] = rng.uniform(-0.5, 0.5, 2)  # sliding: friction in the middle zone
        d.qvel[adr + 5] = rng.uniform(-2, 2)
    return d


@pytest.fixture(scope="module")
def slide():
    """MuJoCo C's state and MJX's on it: both Newton directions on one solver context, and the
    accelerations of a forward pass with sim.newton installed."""
    m = mujoco.MjModel.from_xml_string(_SLIDE)
    mx = mjx.put_model(m)
    d = _state(m)
    dx = mjx.put_data(m, d)

    @jax.jit
    def ours(dx):
        with jax.numpy_dtype_promotion("standard"), jax.numpy_rank_promotion("allow"):
            dx = mjx.forward(mx, dx)
            ctx = newton.solver.Context.create(mx, dx, grad=False)
            directions = [f(mx, dx, ctx).Mgrad for f in (newton.update_gradient, _MJX)]
            return directions, ctx.h, dx.qacc

    (mine, theirs), h, qacc = jax.tree.map(np.asarray, ours(dx))
    mujoco.mj_forward(m, d)
    return dict(mine=mine, theirs=theirs, h=h, qacc=qacc, qacc_c=d.qacc.copy())


_MJX = newton._MJX_UPDATE_GRADIENT


def test_the_newton_direction_is_mjx_own(slide):
    """The Newton direction M / grad of sim.newton's per-block Hessian equals MJX's dense one
    on the same solver context (float32 rounding apart), with cone blocks in play."""
    assert np.abs(slide["h"]).max() > 0, "no contact in the cone's middle zone: a vacuous test"
    mine, theirs = slide["mine"], slide["theirs"]
    assert np.all(np.isfinite(mine))
    np.testing.assert_allclose(mine, theirs, rtol=1e-3, atol=1e-3 * np.abs(theirs).max())


def test_the_accelerations_agree_with_mujoco_c(slide):
    """A forward pass's accelerations with sim.newton installed agree with MuJoCo C's on the
    same state, condims 3, 4 and 6 sliding on the floor (MJX's own Newton step gives the same
    direction: the test above)."""
    scale = np.abs(slide["qacc_c"]).max()
    assert scale > 1.0  # the contacts push
    np.testing.assert_allclose(slide["qacc"], slide["qacc_c"], atol=2e-2 * scale)
