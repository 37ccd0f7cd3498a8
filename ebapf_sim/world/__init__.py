"""Worlds: frozen records (:mod:`.spec`), the strict TOML loader (:mod:`.loader`), the writer
(:mod:`.toml`), grid-map readers (:mod:`.mapfiles`) and their conversion to worlds (:mod:`.maps`)."""

from ebapf_sim.world.loader import load_world, world_from_dict
from ebapf_sim.world.mapfiles import MAP_SUFFIXES, GridMap, read_grid_map
from ebapf_sim.world.maps import MapImport, import_map, is_map_file, open_world
from ebapf_sim.world.spec import (
    CIRCLE_SEGMENTS,
    AgentSpec,
    GoalSpec,
    MoverSpec,
    ObstacleSpec,
    RobotSpec,
    SensorSpec,
    WorldError,
    WorldSpec,
)
from ebapf_sim.world.toml import to_toml

__all__ = ["CIRCLE_SEGMENTS", "MAP_SUFFIXES", "AgentSpec", "GoalSpec", "GridMap", "MapImport", "MoverSpec",
           "ObstacleSpec", "RobotSpec",
           "SensorSpec", "WorldError", "WorldSpec", "import_map", "is_map_file", "load_world", "open_world",
           "read_grid_map", "to_toml", "world_from_dict"]
