"""Controllers: the source model, the detector, and stall/escape outcomes on the paper worlds."""

import math

import numpy as np
import pytest

from ebapf_sim.controllers import (
    ApfController,
    ParamError,
    controller_class,
    controller_names,
    make_controller,
    make_params,
    param_names,
    register,
)
from ebapf_sim.controllers import registry as _registry
from ebapf_sim.controllers.equilibrium import EquilibriumDetector
from ebapf_sim.controllers.sources import draw_source_angle, has_vanished, point_a_angle, vanished_event
from ebapf_sim.episode import run_episode
from ebapf_sim.types import VirtualSource

PAPER = ("paper_collinear", "paper_wall_gap", "paper_complex")


def test_point_a_points_away_from_the_obstacle():
    assert point_a_angle(np.array([0.0, 0.0]), np.array([1.0, 0.0])) == pytest.approx(math.pi)
    assert point_a_angle(np.array([0.0, 0.0]), np.array([0.0, -2.0])) == pytest.approx(math.pi / 2)


def test_gaussian_angle_mean_and_spread():
    rng = np.random.default_rng(42)
    theta_a = 0.7
    draws = np.array([draw_source_angle(rng, theta_a, 30.0) for _ in range(20000)])
    dev = np.degrees((draws - theta_a + math.pi) % (2 * math.pi) - math.pi)
    assert abs(dev.mean()) < 0.7
    assert dev.std() == pytest.approx(30.0, rel=0.03)
    assert np.all((draws >= -math.pi) & (draws < math.pi))


def test_gaussian_angle_wraps_to_pm_180():
    rng = np.random.default_rng(0)
    draws = np.array([draw_source_angle(rng, math.pi - 0.05, 40.0) for _ in range(2000)])
    assert np.all((draws >= -math.pi) & (draws < math.pi))
    assert (draws < 0).any()  # some draws crossed +180 and wrapped


SRC = VirtualSource(ident=0, position=(1.0, 0.0), spawn_point=(0.0, 0.0), radius_m=1.0, gain=4.0,
                    influence_m=2.5, born_step=0)


def test_vanish_rules():
    # the literal reading: gone as soon as the robot is farther than R from the source
    assert not has_vanished("literal", SRC, np.array([0.0, 0.0]), 0.25)
    assert has_vanished("literal", SRC, np.array([-0.01, 0.0]), 0.25)
    # spawn rule: lives while the robot stays within R of where the source was injected
    assert not has_vanished("spawn", SRC, np.array([-0.9, 0.0]), 0.25)
    assert has_vanished("spawn", SRC, np.array([-1.01, 0.0]), 0.25)
    # influence rule: lives until the robot's clearance to the source exceeds its range
    assert not has_vanished("influence", SRC, np.array([-1.7, 0.0]), 0.25)
    assert has_vanished("influence", SRC, np.array([-1.8, 0.0]), 0.25)
    with pytest.raises(ValueError):
        has_vanished("never", SRC, np.zeros(2), 0.25)


def test_vanished_event():
    e = vanished_event(SRC, 12, "replaced")
    assert (e.kind, e.step, e.position, e.detail, e.data) == ("source_vanished", 12, (1.0, 0.0), "source 0 replaced",
                                                              (("source", 0),))


def test_registry_decorator_and_call_forms():
    names = controller_names()
    assert names[:4] == ["apf", "ebapf", "random_walk", "virtual_target"]  # the paper's two first
    try:
        @register("test_decorated")
        class Decorated(ApfController):
            name = "test_decorated"

        assert controller_class("test_decorated") is Decorated  # the decorator returns the class itself
        assert register("test_called", Decorated) is Decorated
        assert controller_names() == [*names, "test_decorated", "test_called"]
        with pytest.raises(ValueError, match="'apf' is already registered"):
            register("apf", Decorated)
        with pytest.raises(ValueError, match="already registered"):
            register("test_decorated")(ApfController)
        assert controller_class("apf") is ApfController  # a refused duplicate changes nothing
    finally:
        _registry._REGISTRY.pop("test_decorated", None)
        _registry._REGISTRY.pop("test_called", None)
    assert controller_names() == names


def test_param_names_in_declaration_order():
    names = param_names(controller_class("ebapf").Params)
    assert names[:7] == ("ka", "q_n", "d_max_m", "kr", "rho0_m", "rho_min_m", "v_mps")
    assert names[13:] == ("source_offset_m", "sigma_deg", "source_kr", "source_rho0_m", "source_fmax_n",
                          "vanish")  # after APF's
    assert len(set(names)) == len(names) and param_names(controller_class("apf").Params) == names[:13]


def test_did_you_mean():
    from ebapf_sim.validate import did_you_mean

    assert did_you_mean("sigma", ["R", "sigma_deg", "kr"]) == " (did you mean 'sigma_deg'?)"
    assert did_you_mean("zzzz", ["R", "sigma_deg"]) == ""
    assert did_you_mean("x", []) == ""
    with pytest.raises(ParamError, match=r"unknown controller 'ebapff' \(did you mean 'ebapf'\?\); choose from apf"):
        controller_class("ebapff")


def test_detector_fires_when_stuck_and_counts_each_window():
    det = EquilibriumDetector(window_steps=10, progress_m=0.1)
    fired = [det.update(np.array([1.0, 1.0 + 1e-4 * k]), at_goal=False) for k in range(35)]
    assert [k for k, f in enumerate(fired) if f] == [10, 21, 32]


def test_detector_quiet_when_moving_or_at_goal():
    det = EquilibriumDetector(window_steps=10, progress_m=0.1)
    assert not any(det.update(np.array([0.05 * k, 0.0]), at_goal=False) for k in range(100))
    assert not any(det.update(np.array([1.0, 1.0]), at_goal=True) for _ in range(100))


def test_params_parsing_and_errors():
    p = make_params("ebapf", {"kr": "0.8", "sigma_deg": 30, "vanish": "literal"})
    assert (p.kr, p.sigma_deg, p.vanish) == (0.8, 30.0, "literal")
    with pytest.raises(ParamError, match="did you mean 'sigma_deg'"):
        make_params("ebapf", {"sigma": "3"})
    with pytest.raises(ParamError, match="expected float"):
        make_params("apf", {"kr": "x"})
    with pytest.raises(ParamError, match="vanish"):
        make_params("ebapf", {"vanish": "sometimes"})
    with pytest.raises(ParamError, match="source_offset_m: unknown parameter for controller 'apf'"):
        make_params("apf", {"source_offset_m": "1"})  # classical APF has no sources
    with pytest.raises(ParamError, match="unknown controller"):
        make_controller("ebapff")


@pytest.mark.parametrize("stem", PAPER)
def test_classical_apf_stalls_on_paper_worlds(world_of, stem):
    r = run_episode(world_of(stem), "apf", seed=0, compute_optimal=False)
    assert not r.reached_goal
    assert r.outcome == "stalled"
    assert r.equilibria >= 1
    assert r.collisions == 0
    assert any(e.kind == "equilibrium" for e in r.events)


@pytest.mark.slow
@pytest.mark.parametrize("stem", PAPER)
def test_ebapf_escapes_paper_worlds(world_of, stem):
    results = [run_episode(world_of(stem), "ebapf", seed=s, compute_optimal=False) for s in range(4)]
    assert all(r.reached_goal for r in results)
    assert all(r.collisions == 0 for r in results)
    assert all(r.sources_injected >= 1 for r in results)


def test_literal_vanish_rule_degenerates_to_apf(world_of):
    """Read literally, each source lives one step and the robot stays stuck at the wall gap."""
    w = world_of("paper_wall_gap")
    r = run_episode(w, "ebapf", seed=0, params={"vanish": "literal", "max_steps": 1500}, compute_optimal=False)
    assert not r.reached_goal
    assert r.sources_injected >= 5
    born = {dict(e.data)["source"]: e.step for e in r.events if e.kind == "source_injected"}
    lives = [e.step - born[dict(e.data)["source"]] for e in r.events if e.kind == "source_vanished"]
    assert len(lives) >= 5
    assert np.median(lives) <= 2


def test_source_must_reach_the_robot(world_of):
    with pytest.raises(ValueError, match="source_rho0_m"):
        run_episode(world_of("paper_collinear"), "ebapf", params={"source_offset_m": 2.5, "source_rho0_m": 2.6})
