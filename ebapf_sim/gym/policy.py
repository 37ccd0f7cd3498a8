"""``ControllerPolicy``: a registered ebapf_sim controller acting as a policy on a :class:`NavEnv`."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from ebapf_sim.controllers import ParamError, controller_class, make_params
from ebapf_sim.controllers.registry import canonical_name
from ebapf_sim.gym.env import NavEnv
from ebapf_sim.params import SIM_KEYS, split_params
from ebapf_sim.types import Controller, ControlTrace


class ControllerPolicy:
    """Turns a shipped controller into a policy: ``action = policy(obs)``.

    The controller acts on the episode's full :class:`ebapf_sim.Observation` (``env.unwrapped.observation``,
    which holds the occupancy grid its field is built from), not on the Gymnasium observation; its
    world-frame force is returned in the robot frame, as the env's action. After each ``env.reset`` call
    :meth:`reset` with the env: the controller is built (parameters: the world's ``[controller]`` table, then
    ``params``) and reset with the episode's task and the very generator the episode gives a controller, so
    the run is the one ``run_episode(world, name, seed=s)`` makes, step for step; the controller is attached
    to the env (:meth:`NavEnv.attach`), so the episode's result names it and reports its counters.

    Args:
        controller: a registered controller name (``apf``, ``ebapf``, ``ebapf_plus``, ...).
        params: controller parameter overrides (strings or values, as ``--set``); simulation parameters
            go to the env.

    Attributes:
        controller: the controller instance (after :meth:`reset`).
        gave_up: the controller asked to end the episode (``apf`` at its first equilibrium); the env does
            not end on it (``run_episode`` would end as ``stalled``), so a caller that wants the same run
            stops there.
        trace: the controller's last :class:`ebapf_sim.ControlTrace`.
    """

    def __init__(self, controller: str, params: Mapping[str, Any] | None = None):
        if not isinstance(controller, str):
            raise ParamError(f"controller: expected a registered controller's name, got {controller!r}")
        self.name = controller
        self._cls = controller_class(controller)
        self.params = dict(params or {})
        for key in self.params:
            if canonical_name(key) in SIM_KEYS:
                raise ParamError(f"{key}: a simulation parameter: give it to the env (params=...)")
        make_params(controller, self.params)  # every value checked now (the world's table is added at reset)
        self.controller: Controller | None = None
        self.gave_up = False
        self.trace: ControlTrace | None = None
        self._env: NavEnv | None = None
        self._resets = -1

    def reset(self, env: gym.Env) -> None:
        """Build and reset the controller for the episode ``env`` (a NavEnv, possibly wrapped) has just begun."""
        nav = env.unwrapped
        if not isinstance(nav, NavEnv):
            raise TypeError(f"ControllerPolicy acts on a NavEnv, not {type(nav).__name__}")
        if nav.task is None or nav.resets == 0:
            raise RuntimeError("ControllerPolicy.reset(env): call env.reset() first")
        _, ctrl_params = split_params(self.name, self.params, nav.world)
        ctrl = self._cls(ctrl_params)
        try:
            ctrl.reset(rng=nav.policy_rng, task=nav.task)
        except ParamError:
            raise
        except ValueError as exc:
            raise ParamError(str(exc)) from None
        nav.attach(ctrl)
        self.controller, self._env, self._resets = ctrl, nav, nav.resets
        self.gave_up = False
        self.trace = None

    def __call__(self, obs: Any = None) -> np.ndarray:
        """The controller's force for the env's current step (N, robot frame); ``obs`` is not read."""
        nav = self._env
        if nav is None or self.controller is None or nav.resets != self._resets:
            raise RuntimeError("ControllerPolicy: call policy.reset(env) after every env.reset()")
        cmd, self.trace = self.controller.act(nav.observation)
        self.gave_up = self.gave_up or cmd.give_up
        return nav.to_robot_frame(cmd.force)
