"""A Gymnasium environment over the stepping API: ``ebapf_sim/Nav-v0`` (needs the ``gym`` extra).

Importing this module registers the environment::

    import gymnasium
    import ebapf_sim.gym
    from ebapf_sim.gym import ControllerPolicy

    env = gymnasium.make("ebapf_sim/Nav-v0", world="paper_wall_gap", render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    policy = ControllerPolicy("ebapf")        # or your own: action = f(obs)
    policy.reset(env)                         # after every env.reset()
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        done = terminated or truncated
    print(info["result"])                     # EpisodeResult.as_dict(): outcome, steps, path length, ...
    frame = env.render()                      # (rows, cols, 3) uint8

Keyword arguments (:class:`NavEnv`): ``world`` (a name looked up in ``./worlds``, ``$EBAPF_WORLDS``, the
checkout's ``worlds/``; a path to a world file or a grid map; or a ``WorldSpec``; default
``paper_wall_gap``), ``params`` (simulation overrides ``dt_s``, ``substeps``, ``cell_m``, ``max_steps`` as
for ``--set``), ``max_steps``, ``render_mode`` (``None`` or ``"rgb_array"``), ``reward``
(:class:`RewardWeights`).

**Robot frame.** The robot is a disc that does not rotate; its frame is the sensor's: x along the
sensor heading, y 90° to its left. With a 360° sensor the heading is the world's ``robot.heading_deg``
and never changes (0 in every shipped world, where the robot frame *is* the world frame); with a
narrower field of view it follows the direction of motion, as the sensor does. ``info["heading_rad"]``
is the heading in the world frame.

**Observation** (a ``Dict`` of ``float32`` arrays; ``gymnasium.wrappers.FlattenObservation`` makes it one
``Box``: goal, ranges, velocity):

- ``ranges`` ``(rays,)``: the range scan (m) in ``[0, sensor range]``, the sensor range where a beam hit
  nothing; beam ``i`` points ``ebapf_sim.sensors.beam_angles(rays, fov_deg)[i]`` from the heading
  (-180° + i·360°/rays for a 360° sensor).
- ``goal`` ``(2,)``: the goal minus the robot's position (m), robot frame.
- ``velocity`` ``(2,)``: the robot's velocity (m/s), robot frame.

**Action**: the force on the robot (N), robot frame, ``Box(-max_force, max_force, (2,), float32)``; the
physics clips its norm to ``max_force`` (the box's corners exceed it) and takes it as float64, so a
float64 action is applied unrounded. ``gymnasium.wrappers.RescaleAction(env, -1, 1)`` normalises it.

**Reward** per step: ``progress_per_m · (d_before − d_after) − contact_penalty · new_contacts +
goal_bonus · [goal reached]``, where ``d`` is the distance from the robot's centre to the goal (m) and
``new_contacts`` counts contacts of any kind (obstacles, movers) that began during the step. Defaults 1 per m,
1, 10: an episode's return is the distance covered toward the goal, minus one per contact, plus 10 at the goal.

**End.** ``terminated`` when the robot's centre is within the goal tolerance; contacts do not end the
episode (the physics keeps the robot out of the walls). ``truncated`` when the step budget runs out
(``max_steps``, default the automatic budget: no ``TimeLimit`` wrapper is needed).

**Info**, every step: ``step``, ``distance_m`` (to the goal), ``heading_rad``, ``contacts`` (so far) and
``events`` (this step's events as dicts: ``contact``, ``goal_reached``, ``timeout``); on the last step
also ``result`` (``EpisodeResult.as_dict()``; its controller is ``policy``, or the attached
controller's name and counters, see ``NavEnv.attach``). ``env.unwrapped.observation`` is the
episode's full :class:`ebapf_sim.Observation` (position, scan, occupancy grid) and
``env.unwrapped.episode`` the :class:`ebapf_sim.Episode` itself.

**Seeding.** ``reset(seed=s)`` runs the episode with seed ``s`` (its ``SeedSequence`` drives sensor noise
and, through ``env.unwrapped.policy_rng``, a controller-policy): the episode ``run_episode(world, name,
seed=s)`` runs. ``reset()`` draws the next episode's seed from the env's generator (``np_random``), so a
sequence of resets after one seeded reset is reproducible, and unseeded from the start it is random.

**Render.** ``render_mode="rgb_array"`` draws with numpy alone (no display, no plotting library): the world
north up, 512 pixels along its longer side; the true obstacles light grey, the robot's occupancy grid dark
grey, its path blue, the goal green, the robot red with a white line along the heading
(:mod:`ebapf_sim.gym.raster`).
"""

from gymnasium.envs.registration import register, registry

from ebapf_sim.gym.env import NavEnv, RewardWeights, resolve_world
from ebapf_sim.gym.policy import ControllerPolicy

ENV_ID = "ebapf_sim/Nav-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="ebapf_sim.gym.env:NavEnv", kwargs={"world": "paper_wall_gap"})

__all__ = ["ENV_ID", "ControllerPolicy", "NavEnv", "RewardWeights", "resolve_world"]
