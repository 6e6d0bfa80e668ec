"""A physics world on MuJoCo: the mechanisms as articulated bodies with
contact, friction and a compliant gripper; ``docs/physics.md``."""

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
