"""The Gymnasium environment ebapf_sim/Nav-v0: API conformance, controller policies, reward, frames, seeding."""

import dataclasses
import math
import warnings

import gymnasium
import numpy as np
import pytest
import shapely
from gymnasium.utils.env_checker import check_env, data_equivalence

from ebapf_sim.controllers import ParamError, controller_names
from ebapf_sim.episode import run_episode
from ebapf_sim.gym import ENV_ID, ControllerPolicy, NavEnv, RewardWeights, raster
from ebapf_sim.world import WorldError, world_from_dict
from tests.conftest import WORLDS

FIXTURES = WORLDS.parent / "tests" / "fixtures"

NORMALISE_HINT = "we recommend using a symmetric and normalized space"
WRAPPED_HINT = "is different from the unwrapped version"


def checker_warnings(env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    return [str(w.message) for w in caught]


def only_known(messages, *hints):
    """Every warning is one of the expected hints, and each hint was given."""
    assert all(any(h in m for h in hints) for m in messages), messages
    assert all(any(h in m for m in messages) for h in hints), messages


def strip_wall(d):
    return {k: v for k, v in d.items() if k != "wall_time_s"}


def noisy_world():
    return world_from_dict({"name": "noisy", "bounds": [0, 0, 12, 8], "robot": {"start": [1.05, 4.05]},
                            "goal": {"position": [11.05, 4.05]}, "sensor": {"noise_std": 0.05},
                            "obstacles": [{"circle": {"center": [6.05, 4.05], "radius": 0.8}}]})


def rollout(env, policy, *, seed):
    """Run ``policy`` to the end (or until it gives up, as run_episode does); return rewards and infos."""
    obs, info = env.reset(seed=seed)
    policy.reset(env)
    rewards, infos = [], [info]
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        assert env.observation_space.contains(obs)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated or policy.gave_up:
            return rewards, infos


# -- Gymnasium conformance -------------------------------------------------------------------------

@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_check_env_unwrapped(render_mode):
    env = gymnasium.make(ENV_ID, world="paper_wall_gap", render_mode=render_mode)
    # the one remark: the action is a force in newtons, not a normalised [-1, 1] box
    only_known(checker_warnings(env.unwrapped), NORMALISE_HINT)


def test_check_env_with_the_wrappers_from_make():
    env = gymnasium.make(ENV_ID, world="paper_collinear", render_mode="rgb_array")
    assert env.unwrapped is not env
    only_known(checker_warnings(env), NORMALISE_HINT, WRAPPED_HINT)


def test_spaces_follow_the_world():
    env = gymnasium.make(ENV_ID)  # default world: paper_wall_gap
    nav = env.unwrapped
    assert nav.world.name == "paper-wall-gap"
    obs_space = nav.observation_space
    assert list(obs_space) == ["goal", "ranges", "velocity"]
    assert obs_space["ranges"].shape == (36,) and obs_space["ranges"].high.max() == np.float32(3.0)
    assert obs_space["velocity"].high.tolist() == [1.0, 1.0]
    assert nav.action_space.low.tolist() == [-10.0, -10.0] and nav.action_space.high.tolist() == [10.0, 10.0]
    assert nav.action_space.dtype == np.float32
    assert nav.metadata["render_fps"] == pytest.approx(20.0)
    obs, info = env.reset(seed=0)
    assert obs["goal"].tolist() == [16.0, 0.0]  # goal (18.05, 10.05) minus start (2.05, 10.05), heading 0
    assert obs["velocity"].tolist() == [0.0, 0.0]
    assert info["distance_m"] == pytest.approx(16.0) and info["events"] == [] and info["step"] == 0


def test_flatten_and_rescale_wrappers():
    env = gymnasium.wrappers.RescaleAction(
        gymnasium.wrappers.FlattenObservation(gymnasium.make(ENV_ID, world="paper_wall_gap")),
        np.float32(-1.0), np.float32(1.0))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2 + 36 + 2,)
    assert obs[:2].tolist() == [16.0, 0.0]  # goal first, then ranges, then velocity
    obs, *_ = env.step(np.array([1.0, 0.0], dtype=np.float32))  # full force along +x
    assert obs[-2] == pytest.approx(0.5)  # 2 substeps of 10 N on 1 kg for 0.025 s


# -- the shipped controllers as policies -------------------------------------------------------------

@pytest.mark.parametrize(("world", "seed"), [("paper_collinear", 0), ("paper_wall_gap", 3), ("paper_complex", 1)])
def test_ebapf_through_the_env_is_run_episode(world, seed, world_of):
    expected = run_episode(world_of(world), "ebapf", seed=seed)
    assert expected.reached_goal
    env = gymnasium.make(ENV_ID, world=world)
    policy = ControllerPolicy("ebapf")
    rewards, infos = rollout(env, policy, seed=seed)
    episode = env.unwrapped.episode
    got = episode.result()
    assert got.steps == expected.steps == len(rewards)
    assert np.array_equal(got.trajectory, expected.trajectory)  # bit for bit, every step
    assert env.unwrapped.observation.position.tobytes() == expected.trajectory[-1].tobytes()
    assert strip_wall(infos[-1]["result"]) == strip_wall(expected.as_dict())
    kinds = ("contact", "goal_reached", "timeout")
    assert ([e.as_dict() for e in got.events]
            == [e.as_dict() for e in expected.events if e.kind in kinds])
    assert [e["kind"] for e in infos[-1]["events"]] == ["goal_reached"]
    # reward: the distance covered plus the goal bonus (no contacts)
    d0, d_end = infos[0]["distance_m"], infos[-1]["distance_m"]
    assert rewards[-1] == pytest.approx(infos[-2]["distance_m"] - d_end + 10.0, abs=1e-12)
    assert sum(rewards) == pytest.approx(d0 - d_end + 10.0, abs=1e-9)


@pytest.mark.parametrize("name", controller_names())
def test_every_controller_acts_through_the_env_as_in_run_episode(name, world_of):
    w = world_of("paper_wall_gap")
    expected = run_episode(w, name, seed=2, max_steps=1500)
    env = NavEnv(w, max_steps=1500)
    policy = ControllerPolicy(name)
    _, infos = rollout(env, policy, seed=2)
    got = env.episode.result()
    assert got.steps == expected.steps
    assert np.array_equal(got.trajectory, expected.trajectory)
    assert policy.gave_up == (expected.outcome == "stalled")
    counters = policy.controller.counters()
    assert (got.equilibria, got.sources_injected) == (expected.equilibria, expected.sources_injected)
    assert got.equilibria == counters.get("equilibria", 0)
    if not policy.gave_up:
        assert infos[-1]["result"]["outcome"] == expected.outcome


def test_policy_takes_the_world_table_and_its_own_params(world_of):
    w = dataclasses.replace(world_of("paper_wall_gap"), controller=(("sigma_deg", 45.0),))
    env = NavEnv(w)
    env.reset(seed=4)
    policy = ControllerPolicy("ebapf", params={"source_offset_m": "0.6"})
    policy.reset(env)
    assert policy.controller.params.sigma_deg == 45.0 and policy.controller.params.source_offset_m == 0.6
    expected = run_episode(w, "ebapf", seed=4, params={"source_offset_m": "0.6"}, max_steps=600)
    env = NavEnv(w, max_steps=600)
    rollout(env, policy, seed=4)
    assert np.array_equal(env.episode.result().trajectory, expected.trajectory)


def test_policy_must_be_reset_after_each_env_reset():
    env = NavEnv("paper_collinear")
    policy = ControllerPolicy("ebapf")
    with pytest.raises(RuntimeError, match="env.reset"):
        policy.reset(env)
    obs, _ = env.reset(seed=0)
    with pytest.raises(RuntimeError, match="after every env.reset"):
        policy(obs)
    policy.reset(env)
    env.step(policy(obs))
    obs, _ = env.reset(seed=1)
    with pytest.raises(RuntimeError, match="after every env.reset"):
        policy(obs)
    with pytest.raises(TypeError, match="NavEnv"):
        policy.reset(gymnasium.make("CartPole-v1"))


# -- reward, termination, truncation ---------------------------------------------------------------

def test_reward_is_the_progress_toward_the_goal():
    env = NavEnv("paper_wall_gap")
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.zeros(2))
    assert reward == 0.0 and not terminated and not truncated and info["step"] == 1
    # two substeps of h = 0.025 s; each moves the body with its velocity, then adds a h to it:
    # from rest under a = 10 m/s^2, x = 0 + a h^2 and v = 2 a h
    obs, reward, *_ = env.step(np.array([10.0, 0.0]))
    assert reward == pytest.approx(10.0 * 0.025**2, rel=1e-12)
    assert obs["velocity"][0] == pytest.approx(0.5, rel=1e-6)
    _, reward, *_ = env.step(np.array([-10.0, 0.0]))  # braking from 0.5 m/s: x = 2 h v0 - a h^2
    assert reward == pytest.approx(2 * 0.025 * 0.5 - 10.0 * 0.025**2, rel=1e-9)


def test_contact_penalty_once_per_new_contact():
    weights = RewardWeights(progress_per_m=0.0, contact_penalty=2.5, goal_bonus=0.0)
    env = NavEnv("paper_wall_gap", reward=weights, max_steps=200)
    env.reset(seed=0)
    rewards, contact_steps = [], []
    for _ in range(120):  # full force into the left border, 1.8 m away
        _, reward, terminated, truncated, info = env.step(np.array([-10.0, 0.0]))
        rewards.append(reward)
        if any(e["kind"] == "contact" for e in info["events"]):
            contact_steps.append(info["step"])
    assert len(contact_steps) == 1 and 30 < contact_steps[0] < 60  # ~1.8 m at 1 m/s, 0.05 s a step
    assert info["contacts"] == 1 and env.episode.result().collisions == 1
    assert rewards[contact_steps[0] - 1] == -2.5
    assert sum(r != 0.0 for r in rewards) == 1


def test_truncated_at_the_step_budget():
    env = NavEnv("paper_collinear", max_steps=5)
    env.reset(seed=0)
    flags = [env.step(np.zeros(2))[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]
    result = env.episode.result()
    assert result.outcome == "timeout" and result.steps == 5
    with pytest.raises(RuntimeError, match="not running"):
        env.step(np.zeros(2))


def test_sim_params_apply(world_of):
    env = NavEnv("paper_collinear", params={"dt_s": "0.1", "max_steps": 7})
    assert env.episode.sim_params.dt_s == 0.1 and env.episode.sim_params.max_steps == 7
    assert env.metadata["render_fps"] == pytest.approx(10.0)
    w = dataclasses.replace(world_of("paper_collinear"), controller=(("substeps", 4), ("sigma_deg", 10.0)))
    assert NavEnv(w).episode.sim_params.substeps == 4  # the world's table; its controller keys are the policy's


# -- frames ----------------------------------------------------------------------------------------

def test_robot_frame_follows_the_heading(world_of):
    w = world_of("paper_wall_gap")
    turned = dataclasses.replace(w, robot=dataclasses.replace(w.robot, heading_deg=90.0))
    env = NavEnv(turned)
    obs, info = env.reset(seed=0)
    assert info["heading_rad"] == pytest.approx(math.pi / 2)
    assert obs["goal"] == pytest.approx([0.0, -16.0], abs=1e-5)  # the goal is on the robot's right
    before = env.observation.position.copy()
    obs, *_ = env.step(np.array([10.0, 0.0]))  # forward = world +y
    moved = env.observation.position - before
    assert moved == pytest.approx([0.0, 10.0 * 0.025**2], abs=1e-12)
    assert obs["velocity"] == pytest.approx([0.5, 0.0], abs=1e-6)


def test_narrow_sensor_heading_follows_motion(world_of):
    w = world_of("paper_wall_gap")
    narrow = dataclasses.replace(w, sensor=dataclasses.replace(w.sensor, fov_deg=180.0, rays=19))
    env = NavEnv(narrow)
    _, info = env.reset(seed=0)
    assert info["heading_rad"] == 0.0
    obs, _, _, _, info = env.step(np.array([0.0, 10.0]))  # left, in the robot frame = world +y
    assert info["heading_rad"] == pytest.approx(math.pi / 2)  # the sensor now looks where it goes
    assert obs["velocity"] == pytest.approx([0.5, 0.0], abs=1e-6)
    assert env.to_robot_frame(env.to_world_frame(np.array([1.0, 2.0]))) == pytest.approx([1.0, 2.0])


# -- determinism and seeding -----------------------------------------------------------------------

def test_two_envs_same_seed_same_actions_identical():
    runs = []
    for _ in range(2):
        env = NavEnv(noisy_world(), max_steps=150)
        env.action_space.seed(11)
        obs, info = env.reset(seed=9)
        trace = [(obs, info)]
        done = False
        while not done:
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            trace.append((obs, reward, terminated, truncated, {k: v for k, v in info.items() if k != "result"}))
            done = terminated or truncated
        runs.append((trace, strip_wall(info["result"])))
    (a, res_a), (b, res_b) = runs
    assert len(a) == len(b) == 151 and res_a == res_b
    for x, y in zip(a, b, strict=True):
        assert data_equivalence(x, y, exact=True)


def test_seed_drives_the_sensor_noise():
    env = NavEnv(noisy_world())
    a, _ = env.reset(seed=1)
    b, _ = env.reset(seed=2)
    c, _ = env.reset(seed=1)
    assert not np.array_equal(a["ranges"], b["ranges"])
    assert np.array_equal(a["ranges"], c["ranges"])


def test_unseeded_reset_draws_the_next_seed_from_the_env_generator():
    def seeds(env):
        env.reset(seed=7)
        out = [env.episode.seed]
        for _ in range(3):
            env.reset()
            out.append(env.episode.seed)
        return out

    a, b = seeds(NavEnv("paper_collinear")), seeds(NavEnv("paper_collinear"))
    assert a == b and a[0] == 7 and len(set(a)) == 4
    env = NavEnv("paper_collinear")
    env.reset(seed=8)
    env.reset()
    assert env.episode.seed not in a


# -- rendering -------------------------------------------------------------------------------------

def test_render_rgb_array_layers():
    env = NavEnv("paper_wall_gap", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    r = env._raster
    assert frame.dtype == np.uint8 and frame.shape == (512, round(20.0 * 512 / 20.1), 3)
    assert r.px_per_m == 512 / 20.1

    def at(x, y):
        return tuple(frame[r.pixel((x, y))])

    assert at(2.05, 10.05 + 0.15) == raster.ROBOT  # the disc; at the centre starts the heading line
    assert at(2.05 + 0.2, 10.05) == raster.HEADING
    assert at(2.05 - 0.2, 10.05) == raster.ROBOT
    assert at(2.05, 10.05 + 0.3) == raster.FREE  # the robot's radius is 0.25 m
    assert at(18.05, 10.05) == raster.GOAL
    assert at(10.0, 3.0) == raster.OBSTACLE  # inside the lower wall, not yet seen
    assert at(5.0, 15.0) == raster.FREE
    grid = env.episode.grid
    seen = grid.occupied_centers
    assert len(seen) > 0 and all(at(x, y) == raster.KNOWN for x, y in seen)
    for _ in range(40):
        env.step(np.array([10.0, 0.0]))
    frame = env.render()
    assert at(3.0, 10.05) == raster.TRAIL  # the path behind the robot
    assert at(2.05, 10.05) == raster.TRAIL
    assert NavEnv("paper_wall_gap").render() is None


def test_polygon_mask_is_exact():
    def mask(*rings):
        return raster.polygon_mask([np.asarray(r, dtype=float) for r in rings], (100, 100), 0.0, 10.0, 10.0)

    square = mask([[1.0, 1.0], [3.0, 1.0], [3.0, 3.0], [1.0, 3.0]])  # 10 m x 10 m at 10 px/m
    rows, cols = np.nonzero(square)
    assert square.sum() == 400 and (rows.min(), rows.max(), cols.min(), cols.max()) == (70, 89, 10, 29)
    u = mask([[4, 3], [7, 3], [7, 7], [4, 7], [4, 6.4], [6.4, 6.4], [6.4, 3.6], [4, 3.6]])
    assert u.sum() == 30 * 40 - 24 * 28  # the 3 m x 4 m box minus the 2.4 m x 2.8 m opening
    assert not u[50, 50]  # inside the U's opening: not filled in
    ring = mask([[2, 2], [8, 2], [8, 8], [2, 8]], [[3, 3], [3, 7], [7, 7], [7, 3]])  # a hole, clockwise
    assert ring.sum() == 60 * 60 - 40 * 40 and not ring[50, 50]
    # an irregular star against shapely's point-in-polygon at the pixel centres
    k = np.arange(14)
    radius = np.where(k % 2 == 0, 4.3, 1.7)
    star = np.column_stack([5.03 + radius * np.cos(k * np.pi / 7 + 0.1), 4.97 + radius * np.sin(k * np.pi / 7 + 0.1)])
    xs, ys = np.meshgrid((np.arange(100) + 0.5) / 10.0, 10.0 - (np.arange(100) + 0.5) / 10.0)
    assert np.array_equal(mask(star), shapely.contains_xy(shapely.Polygon(star), xs, ys))


def test_grid_map_with_a_hole_is_drawn_as_shapely_sees_it():
    env = NavEnv(FIXTURES / "lse_arena.yaml", render_mode="rgb_array")  # an arena: one wall region with a hole
    assert any(o.holes for o in env.world.obstacles)
    env.reset(seed=0)
    frame = env.render()
    r = env._raster
    rows, cols = r.shape
    xs, ys = np.meshgrid(r.xs, r.ys)
    inside = np.zeros(r.shape, dtype=bool)
    for o in env.world.obstacles:
        inside |= shapely.contains_xy(o.polygon(), xs, ys)
    assert r.obstacles.any() and (~r.obstacles).any()
    assert np.array_equal(r.obstacles, inside)
    assert frame.shape == (rows, cols, 3)


def test_small_robot_on_a_large_map_stays_visible(world_of):
    w = world_of("paper_wall_gap")
    big = dataclasses.replace(w, bounds=(0.0, 0.0, 200.0, 201.0))  # 2.5 px/m: the robot would be 0.6 px wide
    env = NavEnv(big, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert (frame == raster.ROBOT).all(axis=2).sum() >= 20  # a disc of radius MIN_DISC_PX, less the heading line
    assert (frame == raster.GOAL).all(axis=2).sum() >= 20


# -- bad input -------------------------------------------------------------------------------------

def test_world_lookup(tmp_path, monkeypatch, world_of):
    with pytest.raises(WorldError, match="did you mean 'paper_wall_gap'") as exc:
        NavEnv("paper_wal_gap")
    assert "\n" not in str(exc.value) and str(exc.value).startswith("paper_wal_gap: file: ")
    assert NavEnv(WORLDS / "u_trap.toml").world.name == world_of("u_trap").name
    assert NavEnv(str(WORLDS / "u_trap.toml")).world.name == world_of("u_trap").name
    (tmp_path / "worlds").mkdir()
    (tmp_path / "worlds" / "mine.toml").write_text((WORLDS / "paper_collinear.toml").read_text()
                                                   .replace('name = "paper-collinear"', 'name = "mine"'))
    monkeypatch.chdir(tmp_path)
    assert NavEnv("mine").world.name == "mine"  # ./worlds first
    assert NavEnv("paper_complex").world.name == world_of("paper_complex").name  # then the checkout's
    with pytest.raises(WorldError, match="no such file"):
        NavEnv("missing.toml")


@pytest.mark.parametrize(("kwargs", "error", "message"), [
    ({"params": {"sigma_deg": 10}}, ParamError, "sigma_deg: not a simulation parameter"),
    ({"params": {"dtt": 0.1}}, ParamError, "did you mean 'dt_s'"),
    ({"params": {"dt_s": "-1"}}, ParamError, "dt_s"),
    ({"params": {"dt_s": 0.5}}, ParamError, "dt_s/substeps too large"),
    ({"max_steps": 0}, ParamError, "max_steps: must be an integer in \\[1, 10,000,000\\] \\(got 0\\)"),
    ({"max_steps": 10**8}, ParamError, "max_steps: must be an integer in \\[1, 10,000,000\\]"),
    ({"render_mode": "human"}, ValueError, "render_mode: 'human' is not supported"),
    ({"reward": {"goal_bonuss": 1.0}}, ParamError, "did you mean 'goal_bonus'"),
    ({"reward": {"goal_bonus": -1.0}}, ParamError, "reward.goal_bonus: must be a finite number >= 0"),
])
def test_bad_arguments_are_one_line_errors(kwargs, error, message):
    with pytest.raises(error, match=message) as exc:
        NavEnv("paper_collinear", **kwargs)
    assert "\n" not in str(exc.value)


def test_bad_actions_and_options():
    env = NavEnv("paper_collinear")
    env.reset(seed=0)
    for bad in ([np.nan, 0.0], [1.0, 2.0, 3.0], [[1.0, 2.0]], ["a", "b"], None, np.array([1 + 2j, 0])):
        with pytest.raises(ValueError, match="action: expected 2 finite numbers"):
            env.step(bad)
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"start": [1, 1]})
    with pytest.raises(ParamError, match="unknown controller 'ebap'"):
        ControllerPolicy("ebap")
    with pytest.raises(ParamError, match="dt_s: a simulation parameter"):
        ControllerPolicy("ebapf", params={"dt_s": 0.1})
    with pytest.raises(ParamError, match="dt: a simulation parameter"):  # its alias too
        ControllerPolicy("ebapf", params={"dt": 0.1})
    with pytest.raises(ParamError, match="sigma_deg: must be in"):  # checked when made, not at its reset
        ControllerPolicy("ebapf", params={"sigma_deg": 1000})
    with pytest.raises(ParamError, match="controller: expected a registered controller's name"):
        ControllerPolicy(None)
    with pytest.raises(ParamError, match="reward: expected a RewardWeights or a mapping"):
        NavEnv("paper_collinear", reward=[1, 2, 3])
    env.close()
    env.close()
