"""Worlds: frozen records (:mod:`.spec`), the strict TOML loader (:mod:`.loader`), the writer
(:mod:`.toml`) and the import of published grid maps (:mod:`.maps`)."""

from ebapf_sim.world.loader import load_world, world_from_dict
from ebapf_sim.world.spec import (
    CIRCLE_SEGMENTS,
    GoalSpec,
    ObstacleSpec,
    RobotSpec,
    SensorSpec,
    WorldError,
    WorldSpec,
)
from ebapf_sim.world.toml import to_toml

__all__ = ["CIRCLE_SEGMENTS", "GoalSpec", "ObstacleSpec", "RobotSpec", "SensorSpec", "WorldError", "WorldSpec",
           "load_world", "to_toml", "world_from_dict"]
