"""Parameter names: every alias of PARAM_ALIASES stands for its canonical name wherever parameters are given,
giving both is an error naming both, and what is printed or recorded uses the canonical names."""

import dataclasses

import pytest

from ebapf_sim import bench
from ebapf_sim.controllers import (
    PARAM_ALIASES,
    ParamError,
    controller_class,
    controller_names,
    make_params,
    param_names,
)
from ebapf_sim.episode import Episode, SimParams, run_episode, split_params
from ebapf_sim.recording import RerunRecorder, read_recording
from ebapf_sim.world import load_world

# a value different from the default for every alias (as a string, as --set gives it)
VALUES = {"dt": "0.04", "cell": "0.2", "q": "3", "d_max": "2.5", "rho0": "0.8", "rho_min": "0.03", "v": "0.6",
          "f_sat": "1.2", "R": "0.7", "source_rho0": "2.2", "source_fmax": "4", "walk_force": "1.5"}


def controller_for(name: str) -> str:
    """A controller having the canonical parameter ``name`` (any controller for a simulation key)."""
    if name in param_names(SimParams):
        return "ebapf"
    return next(c for c in controller_names() if name in param_names(controller_class(c).Params))


def test_the_alias_table_maps_onto_parameters_and_no_alias_is_a_field():
    fields = set(param_names(SimParams))
    for c in controller_names():
        fields |= set(param_names(controller_class(c).Params))
    assert set(PARAM_ALIASES) == set(VALUES)
    assert set(PARAM_ALIASES.values()) <= fields
    assert not set(PARAM_ALIASES) & fields
    assert len(set(PARAM_ALIASES.values())) == len(PARAM_ALIASES)


@pytest.mark.parametrize("alias", sorted(PARAM_ALIASES))
def test_an_alias_and_its_canonical_name_give_the_same_parameters(alias):
    canon = PARAM_ALIASES[alias]
    ctrl = controller_for(canon)
    by_alias = split_params(ctrl, {alias: VALUES[alias]})
    by_name = split_params(ctrl, {canon: VALUES[alias]})
    assert by_alias == by_name
    sim, params = by_name
    holder = sim if hasattr(sim, canon) else params
    assert getattr(holder, canon) == float(VALUES[alias]) != getattr(type(holder)(), canon)


def test_make_params_takes_aliases_and_rejects_both_names():
    assert make_params("ebapf", {"R": "0.7"}) == make_params("ebapf", {"source_offset_m": 0.7})
    assert make_params("random_walk", {"walk_force": 2}).walk_force_n == 2.0
    with pytest.raises(ParamError, match=r"^R, source_offset_m: both set source_offset_m; give one of them$"):
        make_params("ebapf", {"R": "0.7", "source_offset_m": "0.7"})
    with pytest.raises(ParamError, match=r"^dt_s, dt: both set dt_s"):
        split_params("apf", {"dt_s": "0.04", "dt": "0.04"})


def test_unknown_keys_are_suggested_by_canonical_name_aliases_included():
    with pytest.raises(ParamError, match=r"^rh0: unknown parameter for controller 'ebapf' \(did you mean 'rho0_m'\?\)"):
        make_params("ebapf", {"rh0": "1"})
    with pytest.raises(ParamError, match=r"did you mean 'source_rho0_m'"):
        make_params("ebapf", {"source_rh0": "1"})
    with pytest.raises(ParamError, match=r"^R: unknown parameter for controller 'apf'"):
        make_params("apf", {"R": "1"})  # an alias of a parameter the controller does not have
    with pytest.raises(ParamError, match=r"^walk_force: unknown parameter for controller 'ebapf'"):
        make_params("ebapf", {"walk_force": "1"})


def test_world_tables_take_aliases_and_an_override_replaces_them_under_either_name(tmp_path):
    f = tmp_path / "w.toml"
    f.write_text('name = "w"\nbounds = [0, 0, 10, 10]\n[robot]\nstart = [1, 1]\n[goal]\nposition = [9, 9]\n'
                 '[controller]\nR = 0.7\ndt = 0.04\n')
    w = load_world(f)
    sim, p = split_params("ebapf", {}, w)
    assert (sim.dt_s, p.source_offset_m) == (0.04, 0.7)
    sim, p = split_params("ebapf", {"source_offset_m": "0.9", "dt_s": 0.02}, w)
    assert (sim.dt_s, p.source_offset_m) == (0.02, 0.9)
    sim, p = split_params("apf", {}, w)  # apf has no source offset: the world's R is skipped
    assert sim.dt_s == 0.04 and not hasattr(p, "source_offset_m")
    f.write_text(f.read_text() + "source_offset_m = 0.8\n")
    with pytest.raises(ParamError, match=r"w\.toml: controller: R, source_offset_m: both set source_offset_m"):
        split_params("ebapf", {}, load_world(f))


def test_results_and_recordings_name_parameters_canonically(world_of, tmp_path):
    w = world_of("paper_wall_gap")
    path = tmp_path / "a.rrd"
    by_alias = run_episode(w, "ebapf", seed=3, params={"R": "0.7", "dt": "0.04", "source_fmax": 4}, max_steps=300,
                           recorder=RerunRecorder(path))
    by_name = run_episode(w, "ebapf", seed=3, params={"source_offset_m": 0.7, "dt_s": 0.04, "source_fmax_n": 4.0},
                          max_steps=300)
    assert (by_alias.trajectory == by_name.trajectory).all()
    assert by_alias.params == by_name.params
    names = set(param_names(SimParams)) | set(param_names(controller_class("ebapf").Params))
    assert set(by_alias.params) == names and not set(by_alias.params) & set(PARAM_ALIASES)
    assert (by_alias.params["source_offset_m"], by_alias.params["dt_s"], by_alias.params["source_fmax_n"]) == (
        0.7, 0.04, 4.0)
    recorded = read_recording(path).properties["params"]
    assert set(recorded) == names
    assert (recorded["source_offset_m"], recorded["dt_s"]) == (0.7, 0.04)


def test_episode_takes_aliases_and_rejects_both(world_of):
    w = world_of("paper_collinear")
    assert Episode(w, "ebapf", params={"cell": "0.2"}).sim_params.cell_m == 0.2
    with pytest.raises(ParamError, match="cell, cell_m: both set cell_m"):
        Episode(w, "ebapf", params={"cell": "0.2", "cell_m": "0.2"})


def test_bench_overrides_are_canonical_whichever_name_is_given(world_of):
    w = world_of("paper_collinear")
    assert bench.canonical_overrides("ebapf", {"R": "0.8"}) == (("source_offset_m", 0.8),)
    assert bench.canonical_overrides("apf", {"R": "0.8", "dt": "0.04"}) == (("dt_s", 0.04),)
    by_alias = bench.plan_tasks([w], ["apf", "ebapf"], [0], bench.param_sets({"dt": "0.04"}, {"R": ["0.8", "1"]}),
                                optimal=False)
    by_name = bench.plan_tasks([w], ["apf", "ebapf"], [0],
                               bench.param_sets({"dt_s": "0.04"}, {"source_offset_m": ["0.8", "1"]}), optimal=False)
    assert [t.key for t in by_alias] == [t.key for t in by_name]
    assert [t.params for t in by_alias] == ['{"dt_s":0.04}', '{"dt_s":0.04,"source_offset_m":0.8}',
                                            '{"dt_s":0.04,"source_offset_m":1.0}']
    with pytest.raises(ParamError, match="unknown parameter for controllers apf, ebapf"):
        bench.check_keys(["apf", "ebapf"], ["walk_force"])
    bench.check_keys(["apf", "random_walk"], ["walk_force", "rho0"])  # known under their aliases: no error


def test_cli_takes_aliases_prints_canonical_names_and_rejects_both(tmp_path):
    import json

    from typer.testing import CliRunner

    from ebapf_sim.cli import app

    runner = CliRunner()
    r = runner.invoke(app, ["run", "paper_collinear", "--set", "R=0.7", "--set", "dt=0.04", "--max-steps", "5",
                            "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["sim_time_s"] == 0.2  # 5 steps of dt_s = 0.04
    rrd = tmp_path / "x.rrd"
    r = runner.invoke(app, ["run", "paper_collinear", "--set", "R=0.7", "--set", "source_offset_m=0.7",
                            "--record", str(rrd)])
    assert r.exit_code == 2
    assert r.stderr.strip() == "error: R, source_offset_m: both set source_offset_m; give one of them"
    assert not rrd.exists()
    r = runner.invoke(app, ["controllers"])
    rows = [[c.strip() for c in line.split("│")[1:-1]] for line in r.stdout.splitlines() if "│" in line]
    assert ["ebapf", "source_offset_m", "1.000", "R"] in rows and ["(all)", "dt_s", "0.050", "dt"] in rows
    assert ["apf", "kr", "0.500", ""] in rows


def test_gym_env_and_policy_take_aliases(world_of):
    from ebapf_sim.gym import ControllerPolicy, NavEnv

    assert NavEnv("paper_collinear", params={"dt": "0.1"}).episode.sim_params.dt_s == 0.1
    w = dataclasses.replace(world_of("paper_collinear"), controller=(("cell", 0.2), ("dt", 0.04)))
    env = NavEnv(w, params={"dt_s": 0.02})  # the env's params replace the world's, whichever name each uses
    assert (env.episode.sim_params.dt_s, env.episode.sim_params.cell_m) == (0.02, 0.2)
    with pytest.raises(ParamError, match="^dt, dt_s: both set dt_s"):
        NavEnv("paper_collinear", params={"dt": 0.1, "dt_s": 0.1})
    with pytest.raises(ParamError, match=r"^R: not a simulation parameter"):
        NavEnv("paper_collinear", params={"R": 0.7})
    env.reset(seed=0)
    policy = ControllerPolicy("ebapf", params={"R": "0.7"})
    policy.reset(env)
    assert policy.controller.params.source_offset_m == 0.7
