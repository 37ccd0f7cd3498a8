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

try:
    __version__ = version("ebapf_sim")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.1.0"

# The public names are imported on first use (PEP 562): ``import ebapf_sim.recording`` or a command that
# does not simulate does not pay for the simulation's modules (numba and its kernels), and a recording's
# writer process (ebapf_sim.recording.process) imports only what it writes with.
_LAZY = {
    "ParamError": "controllers", "controller_class": "controllers", "controller_names": "controllers",
    "make_controller": "controllers", "register": "controllers",
    "Episode": "episode", "EpisodeResult": "episode", "PhaseTimer": "episode", "StepResult": "episode",
    "run_episode": "episode",
    "SimParams": "params",
    "Command": "types", "Controller": "types", "ControlTrace": "types", "Event": "types", "Observation": "types",
    "TaskInfo": "types", "Viz": "types",
    "WorldError": "world", "WorldSpec": "world", "load_world": "world", "world_from_dict": "world",
}

__all__ = ["Command", "ControlTrace", "Controller", "Episode", "EpisodeResult", "Event", "Observation",
           "ParamError", "PhaseTimer", "SimParams", "StepResult", "TaskInfo", "Viz", "WorldError", "WorldSpec",
           "__version__", "controller_class", "controller_names", "load_world", "make_controller", "register",
           "run_episode", "world_from_dict"]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'ebapf_sim' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f"ebapf_sim.{module}"), name)
    globals()[name] = value  # once: the next lookup is a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
