"""The rigid-body world against analytic answers: force clip, speed bound, contacts, clearance, step guard.

With ``h = dt / substeps`` and the robot's ``a = max_force / mass``, pymunk (Chipmunk) moves the body
with the velocity it had *before* the substep, then adds ``a*h`` to it; the speed is clamped to
``max_speed`` after every substep. So from rest the speed after ``n`` substeps is ``min(n*a*h,
v_max)`` and the position is ``h`` times the sum of the speeds before each substep, exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ebapf_sim.physics import Simulation
from tests.conftest import box_world

DT, SUBSTEPS = 0.05, 2
H = DT / SUBSTEPS


def sim_at(start=(5.0, 5.0), obstacles=(), *, size=10.0, dt=DT, substeps=SUBSTEPS):
    return Simulation(box_world(obstacles, start=start, goal=(size - 1.0, size - 1.0), size=size), dt=dt,
                      substeps=substeps)


def expected_run(a: float, vmax: float, steps: int) -> tuple[list[float], list[float]]:
    """Speed and distance after each control step from rest under a constant acceleration ``a``."""
    v = x = 0.0
    speeds, dists = [], []
    for _ in range(steps):
        for _ in range(SUBSTEPS):
            x += v * H
            v = min(v + a * H, vmax)
        speeds.append(v)
        dists.append(x)
    return speeds, dists


def test_pushing_at_max_force_saturates_at_max_speed():
    sim = sim_at(start=(1.0, 1.0))
    r = sim.world.robot
    u = np.array([3.0, 4.0]) / 5.0
    speeds, dists = expected_run(r.max_force_n / r.mass_kg, r.max_speed_mps, 40)
    assert speeds[0] < r.max_speed_mps and speeds[-1] == r.max_speed_mps  # it does saturate, not at once
    for k in range(40):
        sim.step(100.0 * u)  # ten times max_force: clipped to it
        v = sim.velocity
        assert math.hypot(*v) == pytest.approx(speeds[k], abs=1e-12)
        assert math.hypot(*v) <= r.max_speed_mps * (1 + 1e-12)
        np.testing.assert_allclose(v, speeds[k] * u, atol=1e-12)  # along the force
        np.testing.assert_allclose(sim.position, [1.0, 1.0] + dists[k] * u, atol=1e-12)


def test_a_force_below_max_force_is_applied_as_is():
    sim = sim_at(start=(1.0, 5.0))
    speeds, dists = expected_run(2.0 / sim.world.robot.mass_kg, sim.world.robot.max_speed_mps, 6)
    for k in range(6):
        sim.step(np.array([2.0, 0.0]))
        assert sim.velocity[0] == pytest.approx(speeds[k], abs=1e-12) and sim.velocity[1] == 0.0
    assert speeds[-1] == pytest.approx(2.0 * 6 * DT)  # still accelerating: 0.6 m/s after 0.3 s
    assert sim.position[0] == pytest.approx(1.0 + dists[-1], abs=1e-12)


def test_driven_into_a_wall_one_contact_and_bounded_penetration():
    sim = sim_at(start=(5.0, 5.0))
    r = sim.world.robot
    pens = []
    for _ in range(200):  # about 4.75 m to the wall at 1 m/s: the last 100 steps push against it
        sim.step(np.array([100.0, 0.0]))
        pens.append(r.radius_m - (10.0 - sim.position[0]))
    assert sim.contacts == 1
    pen = pens[-1]
    assert 0.0 < pen <= r.max_speed_mps * H  # at most one substep of travel past contact
    assert pens[-100:] == [pen] * 100  # pressed on, it sinks no deeper
    assert abs(sim.velocity[0]) < 1e-9 and sim.position[1] == pytest.approx(5.0, abs=1e-12)
    assert sim.clearance() == pytest.approx(-pen, abs=1e-9)  # overlapping: a negative clearance


def test_each_new_touch_counts_once_and_a_corner_is_one_contact():
    sim = sim_at(start=(5.0, 5.0))
    for _ in range(150):
        sim.step(np.array([10.0, 0.0]))
    assert sim.contacts == 1
    for _ in range(20):  # back off: the contact ends
        sim.step(np.array([-10.0, 0.0]))
    assert sim.clearance() > 0.1 and sim.contacts == 1
    for _ in range(60):  # and touch again
        sim.step(np.array([10.0, 0.0]))
    assert sim.contacts == 2
    corner = sim_at(start=(5.0, 5.0))
    for _ in range(300):  # into the corner: touching two walls at once is still one contact
        corner.step(np.array([10.0, -10.0]))
    assert corner.contacts == 1
    np.testing.assert_allclose(corner.position, [9.75, 0.25], atol=0.025)


@pytest.mark.parametrize(("start", "expected"), [
    ((3.0, 5.0), 6.0 - 3.0 - 0.25),  # the square's left face is nearest (the border is 3 m away too, tie)
    ((4.0, 5.0), 6.0 - 4.0 - 0.25),  # the face, nearer than the border
    ((4.5, 2.5), math.hypot(6.0 - 4.5, 4.0 - 2.5) - 0.25),  # the square's corner
    ((8.0, 5.0), min(8.0 - 7.0, 10.0 - 8.0) - 0.25),  # the right face, 1 m; the border 2 m
    ((6.5, 8.0), min(8.0 - 6.0, 10.0 - 8.0) - 0.25),  # above the square: top face and border both 2 m
    ((1.0, 9.2), 10.0 - 9.2 - 0.25),  # near the border only
])
def test_clearance_is_the_analytic_distance(start, expected):
    sim = sim_at(start=start, obstacles=[[(6, 4), (7, 4), (7, 6), (6, 6)]])
    assert sim.clearance() == pytest.approx(expected, abs=1e-9)


def test_clearance_is_capped_at_max_distance():
    sim = sim_at(start=(15.0, 15.0), size=30.0)
    assert sim.clearance() == 5.0  # nothing within the default 5 m
    assert sim.clearance(max_distance=20.0) == pytest.approx(15.0 - 0.25, abs=1e-9)


def test_the_step_guard_refuses_a_substep_longer_than_the_radius():
    w = box_world(start=(5.0, 5.0))  # radius 0.25 m, max speed 1 m/s
    with pytest.raises(ValueError, match="dt_s/substeps too large"):
        Simulation(w, dt=0.5, substeps=1)
    with pytest.raises(ValueError, match="dt_s/substeps too large"):
        Simulation(w, dt=0.5, substeps=2)  # exactly one radius per substep is already too far
    Simulation(w, dt=0.5, substeps=3)  # 0.167 m per substep
    Simulation.check_step(w, dt=0.05, substeps=2)
    with pytest.raises(ValueError, match="dt_s/substeps too large"):
        Simulation.check_step(w, dt=0.25, substeps=1)


def test_bounded_clearance_query_equals_the_full_query_along_a_walk(world_of):
    """The clearance query that looks only as far as the last answer + the motion gives the full query's value."""
    w = world_of("cluttered")
    sim = Simulation(w, dt=DT, substeps=SUBSTEPS)
    full = Simulation(w, dt=DT, substeps=SUBSTEPS)
    rng = np.random.default_rng(4)
    for _ in range(400):
        f = rng.normal(0.0, 6.0, 2)
        sim.step(f)
        full.step(f)
        full._near = [None]  # no bound: the whole 5 m
        assert sim.clearance() == full.clearance()
    # teleported far away from the last answer: still the true distance (the bound is only a first try)
    sim.body.position = (10.0, 19.0)
    sim.space.reindex_shapes_for_body(sim.body)
    full.body.position = (10.0, 19.0)
    full.space.reindex_shapes_for_body(full.body)
    full._near = [None]
    assert sim.clearance() == full.clearance()


def test_a_lone_robot_steps_like_a_fleet_of_one():
    """The lone-robot fast path keeps the general path's clip, NaN refusal and clock."""
    a = sim_at()
    b = sim_at()
    b._solo = False  # the general path
    for f in ([3.0, 1.0], [1e308, -1e308], [0.0, 0.0], [-40.0, 2.0]):
        a.step(np.array(f))
        b.step(np.array(f))
        assert a.position.tolist() == b.position.tolist() and a.velocity.tolist() == b.velocity.tolist()
        assert (a.steps, a.time_s) == (b.steps, b.time_s)
    for sim in (a, b):
        with pytest.raises(ValueError, match="not finite"):
            sim.step(np.array([math.nan, 0.0]))
