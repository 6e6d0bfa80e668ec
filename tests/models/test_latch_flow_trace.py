"""The latch flow is traced once per (type, controller) and reused by every step of a
program (``mechppl.models.latch._traced_flow``), with results bit-identical to the flow
traced in place."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.models import get_type
from mechppl.models.base import Controller

#: a controller no other test uses, so its flows are traced fresh here
CTRL = Controller(delta=0.005, substeps=30)


@pytest.mark.parametrize("name", ["latch-1", "latch-2"])
def test_flow_traced_once_per_program_and_bit_identical(name, monkeypatch):
    kind = get_type(name)
    cls = type(kind)
    calls = []
    flow = cls._flow

    def counting(self, k, s, controller):
        calls.append(controller)
        return flow(self, k, s, controller)

    monkeypatch.setattr(cls, "_flow", counting)
    theta = kind.default_prior().sample(jax.random.PRNGKey(0), (64,))
    targets = jax.random.uniform(jax.random.PRNGKey(1), (3, 64, 2), minval=-0.15, maxval=0.15)

    def three_pushes(th, tg):
        x = jax.vmap(kind.start)(th)
        for t in range(3):  # three calls of the step in one program
            x = jax.vmap(lambda a, b, c: kind.step(a, b, c, CTRL))(th, x, tg[t])
        return x

    shared = jax.jit(three_pushes)(theta, targets)
    assert len(calls) == 1  # traced once, not once per call

    def inline_step(th, x, tg):  # the flow traced in place, as before
        k = kind._setup(th, tg)
        s = kind._to_local(th, kind.project(th, x), k)
        return kind._from_local(th, flow(kind, k, s, CTRL), k)

    def three_inline(th, tg):
        x = jax.vmap(kind.start)(th)
        for t in range(3):
            x = jax.vmap(inline_step)(th, x, tg[t])
        return x

    inline = jax.jit(three_inline)(theta, targets)
    np.testing.assert_array_equal(np.asarray(shared), np.asarray(inline))
    assert float(jnp.abs(shared - jax.vmap(kind.start)(theta)).max()) > 0.01  # it moved


def _whiles(jaxpr):
    """Every ``while`` equation of a closed jaxpr, sub-jaxprs included."""
    out = []
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "while":
            out.append(eqn)
        for v in eqn.params.values():
            for sub in v if isinstance(v, (tuple, list)) else (v,):
                inner = getattr(sub, "jaxpr", None)
                if inner is not None and hasattr(inner, "eqns"):
                    out += _whiles(inner)
                elif hasattr(sub, "eqns"):
                    out += _whiles(sub)
    return out


def test_latch1_nested_vmaps_merge_into_one_batched_while():
    """Under vmap ∘ vmap, latch-1's flow is one ``while`` over the merged batch (4 × 16 =
    64 states: ``custom_vmap`` in ``latch._traced_flow``), not a ``while`` re-batched by
    ``while_loop``'s rule at each level; its results are the per-state flow's."""
    kind = get_type("latch-1")
    theta = kind.default_prior().sample(jax.random.PRNGKey(2), (4, 16))
    x0 = jax.vmap(jax.vmap(kind.start))(theta)
    tg = jax.random.uniform(jax.random.PRNGKey(3), (4, 16, 2), minval=-0.15, maxval=0.15)
    step = jax.vmap(jax.vmap(lambda a, b, c: kind.step(a, b, c, CTRL)))
    whiles = _whiles(jax.make_jaxpr(step)(theta, x0, tg).jaxpr)
    assert len(whiles) == 1
    shapes = {tuple(v.aval.shape) for v in whiles[0].invars}
    assert (64,) in shapes and not any(s[:2] == (4, 16) for s in shapes), shapes
    one = jax.jit(lambda a, b, c: kind.step(a, b, c, CTRL))
    got = np.asarray(jax.jit(step)(theta, x0, tg))
    for i, j in ((0, 0), (3, 15), (1, 7)):
        np.testing.assert_array_equal(got[i, j], np.asarray(one(theta[i, j], x0[i, j], tg[i, j])))
