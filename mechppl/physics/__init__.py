"""A physics world on MuJoCo: the mechanisms as articulated bodies with
contact, friction and a compliant gripper; ``docs/physics.md``."""

# the builders beyond the thesis's six types register on import: joints with stops,
# springs or friction, and the spatial types
from mechppl.physics import joints as _joints  # noqa: E402, F401, I001
from mechppl.physics import spatial as _spatial  # noqa: E402, F401
from mechppl.physics.mjcf import (
    BUILDERS,
    PHYSICS_PRESETS,
    PhysicsBody,
    PhysicsParams,
    build_mjcf,
    get_physics,
    register_builder,
)
from mechppl.physics.world import PhysicsWorld, run_many

__all__ = [
    "BUILDERS",
    "PHYSICS_PRESETS",
    "PhysicsBody",
    "PhysicsParams",
    "PhysicsWorld",
    "build_mjcf",
    "get_physics",
    "register_builder",
    "run_many",
]
