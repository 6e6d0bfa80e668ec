"""A test-only mechanism type: one module, nothing else edited, reachable by name.

``toy-rail``: a handle on a rail along x through the start point, no parameters, one
configuration variable ``s`` [m]; a push moves it to the target's x (its nominal step), the
handle is ``(s, 0)``. ``tests/test_toy_type.py`` names it ``"toy_type:RAIL"`` (imported and
registered on first use, :func:`mechppl.models.get_type`) through ``identify``, a TOML study
and the ``Identifier``.
"""

import jax.numpy as jnp

from mechppl.models.custom import custom_type

RAIL = custom_type(
    "toy-rail",
    config_names=("s",),
    config_units=("m",),
    start=lambda theta: jnp.zeros(1),
    handle=lambda theta, x: jnp.stack([x[0], jnp.zeros_like(x[0])]),
    step=lambda theta, x, target: target[:1],
)
