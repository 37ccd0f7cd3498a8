"""ebapf_sim: APF navigation and the equilibrium-breaking APF (EB-APF) in pymunk worlds.

The public API::

    import ebapf_sim
    world = ebapf_sim.load_world("worlds/paper_wall_gap.toml")
    result = ebapf_sim.run_episode(world, "ebapf", seed=0)         # the whole episode
    ep = ebapf_sim.Episode(world, "ebapf", seed=0)                  # or step it yourself
    obs = ep.reset()
    while not ((out := ep.step()).terminated or out.truncated):     # ep.step(force) to drive it yourself
        ...
    ebapf_sim.controller_names()                                    # the registry
"""

from ebapf_sim import signals as _signals

if _signals.started_as_cli():  # before the heavy imports: a signal during them is "interrupted", exit 130
    _signals.cli_startup()

from importlib.metadata import PackageNotFoundError, version  # noqa: E402

from ebapf_sim.controllers import ParamError, controller_class, controller_names, make_controller, register  # noqa: E402
from ebapf_sim.episode import Episode, EpisodeResult, PhaseTimer, StepResult, run_episode  # noqa: E402
from ebapf_sim.params import SimParams  # noqa: E402
from ebapf_sim.types import Command, Controller, ControlTrace, Event, Observation, TaskInfo, Viz  # noqa: E402
from ebapf_sim.world import WorldError, WorldSpec, load_world, world_from_dict  # noqa: E402

try:
    __version__ = version("ebapf_sim")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.1.0"

__all__ = ["Command", "ControlTrace", "Controller", "Episode", "EpisodeResult", "Event", "Observation",
           "ParamError", "PhaseTimer", "SimParams", "StepResult", "TaskInfo", "Viz", "WorldError", "WorldSpec",
           "__version__", "controller_class", "controller_names", "load_world", "make_controller", "register",
           "run_episode", "world_from_dict"]
