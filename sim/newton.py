"""MJX's Newton solver step with elliptic friction cones, without its rows x rows matrix.

The Newton solver's Hessian is ``M + J' C J``, where ``C`` is diagonal (``efc_D`` on the active
rows) except for one ``condim x condim`` block per elliptic contact in its cone's middle zone.
MJX's JAX backend (``solver._update_gradient``) forms ``C`` as a dense ``nefc x nefc`` matrix,
adds each contact's block with its own scatter, and multiplies ``J' C J``: work and memory that
grow as the square of the constraint rows, paid at every solver iteration of every step. Free
clutter (72 contact slots, 216 elliptic rows and more) made it most of a step's time.

:func:`update_gradient` computes the same Hessian as ``J' diag(D a) J`` plus, for the contacts
of each condim, ``sum_i J_i' H_i J_i`` over their ``condim x nv`` row blocks ``J_i``: the same
terms, summed in another order (float32 rounding differs, nothing else). Every other case
(pyramidal cones, the CG solver, capstan friction) goes to MJX's own function unchanged.
``tests/test_sim_newton.py`` checks the two against each other and against MuJoCo C.

:func:`register` installs it in MJX's solver module; importing this module (``sim`` does) calls
it."""

from __future__ import annotations

import jax
import numpy as np
from jax import numpy as jnp

from . import _mjx  # noqa: F401  (first: MJX without its Warp notice)

# isort: split
from mujoco.mjx._src import solver, support
from mujoco.mjx._src.types import ConeType, SolverType

__all__ = ["update_gradient", "register"]

_MJX_UPDATE_GRADIENT = solver._update_gradient
"""MJX's own ``_update_gradient``, for every case :func:`update_gradient` does not take."""


def _cone_blocks(d) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """The elliptic contacts grouped by condim: (condim, their indices among the elliptic
    contacts (``ctx.h``'s first axis), their constraint rows (k, condim)). All static."""
    contact = d._impl.contact
    mask = np.asarray(contact.dim) > 1
    dim = np.asarray(contact.dim)[mask]
    address = np.asarray(contact.efc_address)[mask]
    groups = []
    for condim in np.unique(dim):
        sel = np.nonzero(dim == condim)[0]
        rows = address[sel][:, None] + np.arange(condim)[None, :]
        groups.append((int(condim), sel, rows))
    return groups


def update_gradient(m, d, ctx, use_while_gate: bool = False):
    """MJX's ``solver._update_gradient`` (the gradient and the Newton direction's ``M / grad``),
    with the elliptic Hessian summed per contact block (see the module's docstring)."""
    if not (
        m.opt.solver == SolverType.NEWTON
        and m.opt.cone == ConeType.ELLIPTIC
        and not solver._has_capstan(m, d)
    ):
        return _MJX_UPDATE_GRADIENT(m, d, ctx, use_while_gate)
    grad = ctx.Ma - d.qfrc_smooth - ctx.qfrc_constraint
    jac = d._impl.efc_J
    h = (jac.T * (d._impl.efc_D * ctx.active)) @ jac
    for condim, sel, rows in _cone_blocks(d):
        j_blk = jac[rows]  # (k, condim, nv)
        h_blk = ctx.h[sel, :condim, :condim]  # (k, condim, condim)
        h = h + jnp.einsum("kai,kab,kbj->ij", j_blk, h_blk, j_blk)
    h = support.full_m(m, d) + h
    h_sym = (h + h.T) * 0.5  # as MJX: symmetrized for the Cholesky factorization
    mgrad = jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(h_sym), grad)
    return ctx.replace(grad=grad, Mgrad=mgrad)


def register() -> None:
    """Install :func:`update_gradient` as MJX's ``solver._update_gradient`` (idempotent; the
    solver looks the name up at each call, so models compiled later use it)."""
    solver._update_gradient = update_gradient


def unregister() -> None:
    """Put MJX's own function back (for comparisons)."""
    solver._update_gradient = _MJX_UPDATE_GRADIENT


register()
