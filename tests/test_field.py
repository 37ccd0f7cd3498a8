"""Field math against analytic values and finite differences."""

import dataclasses
import math

import numpy as np
import pytest

from ebapf_sim.controllers import ApfParams
from ebapf_sim.field import (
    FieldParams,
    PotentialField,
    capped_quadratic,
    capped_quadratic_array,
    khatib,
    saturation_clearance,
)
from ebapf_sim.grid import OccupancyGrid
from ebapf_sim.types import VirtualSource

P = FieldParams()  # ka=1, q_n=2, d_max_m=2, kr=0.5, rho0_m=1, rho_min_m=0.02
R = 0.25
GOAL = np.array([8.0, 5.0])


def empty_grid():
    return OccupancyGrid((0.0, 0.0, 10.0, 10.0), 0.1)


def grid_with(points):
    g = empty_grid()
    g.mark_points(np.asarray(points, float))
    return g


def field(**kw):
    return PotentialField(P, robot_radius_m=R, **kw)


def test_attraction_quadratic_inside_d_max():
    f = field()
    s = f.sample(7.0, 5.5, empty_grid(), GOAL)
    d = math.hypot(1.0, 0.5)
    assert s.u_att == pytest.approx(0.5 * P.ka * d * d)
    np.testing.assert_allclose(s.f_att, [P.ka * 1.0, -P.ka * 0.5])


def test_attraction_capped_beyond_d_max():
    f = field()
    s = f.sample(1.0, 5.0, empty_grid(), GOAL)  # 7 m from the goal
    assert np.hypot(*s.f_att) == pytest.approx(P.q_n)
    np.testing.assert_allclose(s.f_att, [P.q_n, 0.0])
    assert s.u_att == pytest.approx(0.5 * P.ka * P.d_max_m**2 + P.q_n * (7.0 - P.d_max_m))


def test_capped_quadratic_values_and_slopes():
    assert capped_quadratic(1.5, 2.0, 3.0, 7.0) == (0.5 * 2.0 * 1.5**2, 3.0)  # quadratic: pull k*e
    assert capped_quadratic(3.0, 2.0, 3.0, 7.0) == (9.0, 6.0)  # the cap itself is still quadratic
    assert capped_quadratic(5.0, 2.0, 3.0, 7.0) == (9.0 + 7.0 * 2.0, 7.0)  # then a line of the given slope
    assert capped_quadratic(0.0, 2.0, 3.0, 7.0) == (0.0, 0.0)


def test_capped_quadratic_array_equals_the_scalar_bit_for_bit():
    e = np.random.default_rng(3).uniform(0.0, 6.0, 500)
    e[:3] = [0.0, 2.0, 2.0 + 1e-12]
    u, du = capped_quadratic_array(e, P.ka, P.d_max_m, P.q_n)
    for k in range(e.shape[0]):
        assert (u[k], du[k]) == capped_quadratic(float(e[k]), P.ka, P.d_max_m, P.q_n)


def test_apf_params_are_field_params_with_the_same_defaults():
    assert issubclass(ApfParams, FieldParams)
    names = [f.name for f in dataclasses.fields(FieldParams)]
    assert [f.name for f in dataclasses.fields(ApfParams)][:len(names)] == names
    assert all(getattr(ApfParams(), n) == getattr(P, n) for n in names)
    with pytest.raises(ValueError, match="rho_min_m"):
        ApfParams(rho_min_m=1.5)  # the field's own check runs for the controller's parameters


def test_repulsion_khatib_value_and_direction():
    g = grid_with([[5.05, 5.05]])  # one occupied cell, centre (5.05, 5.05)
    f = field()
    x, y = 5.05 - 0.75, 5.05  # 0.75 m from the centre: clearance 0.5 m
    s = f.sample(x, y, g, GOAL)
    rho = 0.5
    assert s.clearance_m == pytest.approx(rho)
    assert s.u_rep == pytest.approx(0.5 * P.kr * (1 / rho - 1 / P.rho0_m) ** 2)
    mag = P.kr * (1 / rho - 1 / P.rho0_m) / rho**2
    np.testing.assert_allclose(s.f_rep, [-mag, 0.0], atol=1e-12)


def test_zero_repulsion_beyond_rho0():
    g = grid_with([[5.05, 5.05]])
    s = field().sample(5.05 - (P.rho0_m + R + 0.01), 5.05, g, GOAL)
    assert s.u_rep == 0.0
    np.testing.assert_array_equal(s.f_rep, [0.0, 0.0])


def test_finite_at_contact_and_inside():
    g = grid_with([[5.05, 5.05]])
    f = field()
    for x in (5.05 - R, 5.05 - R + 0.001, 5.05 - 0.01, 5.05):
        s = f.sample(x, 5.05, g, GOAL)
        assert math.isfinite(s.u) and np.all(np.isfinite(s.f_total))
    # below rho_min_m the force keeps its largest value, pointing out of the obstacle
    s = f.sample(5.05 - R - 0.0, 5.05, g, GOAL)
    cap = P.kr * (1 / P.rho_min_m - 1 / P.rho0_m) / P.rho_min_m**2
    assert np.hypot(*s.f_rep) == pytest.approx(cap)
    assert s.f_rep[0] < 0


def test_khatib_continuous_at_rho_min():
    below = khatib(P.rho_min_m - 1e-9, 1.0, 1.0, P.rho_min_m)
    above = khatib(P.rho_min_m + 1e-9, 1.0, 1.0, P.rho_min_m)
    assert below[0] == pytest.approx(above[0], rel=1e-6)
    assert below[1] == pytest.approx(above[1], rel=1e-5)


def test_force_is_negative_gradient_finite_differences():
    rng = np.random.default_rng(3)
    pts = rng.uniform(2.0, 8.0, size=(25, 2))
    g = grid_with(pts)
    src = VirtualSource(ident=0, position=(4.0, 4.0), spawn_point=(4.0, 5.0), radius_m=1.0, gain=4.0,
                        influence_m=2.5, born_step=0)
    f = field(source_fmax_n=4.0)
    h = 1e-6
    checked = 0
    for x, y in rng.uniform(1.0, 9.0, size=(300, 2)):
        s = f.sample(x, y, g, GOAL, (src,))
        # skip points near a tie between two nearest cells (the field is not differentiable there)
        c = g.occupied_centers
        d = np.sort(np.hypot(c[:, 0] - x, c[:, 1] - y))
        if d[1] - d[0] < 1e-3:
            continue
        gx = (f.potential(x + h, y, g, GOAL, (src,)) - f.potential(x - h, y, g, GOAL, (src,))) / (2 * h)
        gy = (f.potential(x, y + h, g, GOAL, (src,)) - f.potential(x, y - h, g, GOAL, (src,))) / (2 * h)
        np.testing.assert_allclose(s.f_total, [-gx, -gy], rtol=1e-4, atol=1e-5)
        checked += 1
    assert checked > 200


def test_source_force_capped():
    src = VirtualSource(ident=0, position=(5.0, 5.0), spawn_point=(5.0, 5.0), radius_m=1.0, gain=4.0,
                        influence_m=2.5, born_step=0)
    f = field(source_fmax_n=3.0)
    mags = [np.hypot(*f.sample(5.0 + d, 5.0, empty_grid(), GOAL, (src,)).f_src) for d in np.linspace(0.26, 3, 60)]
    assert max(mags) == pytest.approx(3.0, rel=1e-6)
    rc = saturation_clearance(4.0, 2.5, 3.0, P.rho_min_m)
    assert 4.0 * (1 / rc - 1 / 2.5) / rc**2 == pytest.approx(3.0, rel=1e-9)
    # beyond its range the source does nothing
    assert np.hypot(*f.sample(5.0 + 2.5 + R + 0.01, 5.0, empty_grid(), GOAL, (src,)).f_src) == 0.0


def test_image_matches_point_samples():
    rng = np.random.default_rng(5)
    g = grid_with(rng.uniform(2.0, 8.0, size=(15, 2)))
    src = VirtualSource(ident=0, position=(3.0, 6.0), spawn_point=(3.0, 5.0), radius_m=1.0, gain=4.0,
                        influence_m=2.5, born_step=0)
    f = field(source_fmax_n=4.0)
    img = f.image(g, GOAL, (src,))
    assert img.u.shape == (g.ny, g.nx)
    c = g.occupied_centers
    for iy, ix in rng.integers(0, 100, size=(200, 2)):
        x, y = img.x0 + (ix + 0.5) * img.cell_m, img.y0 + (iy + 0.5) * img.cell_m
        d = np.sort(np.hypot(c[:, 0] - x, c[:, 1] - y))
        if d[1] - d[0] < 1e-6:
            continue
        s = f.sample(x, y, g, GOAL, (src,))
        assert img.u[iy, ix] == pytest.approx(s.u, rel=1e-5, abs=1e-5)
        np.testing.assert_allclose([img.fx[iy, ix], img.fy[iy, ix]], s.f_total, rtol=1e-4, atol=1e-4)
    assert np.all(np.isfinite(img.u))


def test_params_validated():
    with pytest.raises(ValueError, match="rho_min_m"):
        FieldParams(rho_min_m=2.0)
    with pytest.raises(ValueError, match="kr"):
        FieldParams(kr=-1.0)


def test_subsampled_image_pixels_are_exact_samples():
    g = OccupancyGrid((0.0, 0.0, 25.0, 20.0), 0.1)  # 250 x 200 cells -> every 2nd cell
    rng = np.random.default_rng(8)
    g.mark_points(rng.uniform(3.0, 20.0, size=(40, 2)))
    src = VirtualSource(ident=0, position=(6.0, 7.0), spawn_point=(6.0, 6.0), radius_m=1.0, gain=4.0,
                        influence_m=2.5, born_step=0)
    f = field(source_fmax_n=4.0)
    img = f.image(g, GOAL, (src,), max_side=128)
    assert img.u.shape == (100, 125)
    assert img.cell_m == pytest.approx(0.2)
    c = g.occupied_centers
    for r, k in rng.integers(0, 100, size=(300, 2)):
        x, y = img.x0 + (k + 0.5) * img.cell_m, img.y0 + (r + 0.5) * img.cell_m
        np.testing.assert_allclose([x, y], g.center(2 * k, 2 * r), atol=1e-12)  # a fine cell's centre
        d = np.sort(np.hypot(c[:, 0] - x, c[:, 1] - y))
        if d[1] - d[0] < 1e-6 or d[0] < 1e-6:  # a tie, or on an occupied cell's centre: no direction
            continue
        s = f.sample(x, y, g, GOAL, (src,))
        assert img.u[r, k] == pytest.approx(s.u, rel=1e-5, abs=1e-5)
        np.testing.assert_allclose([img.fx[r, k], img.fy[r, k]], s.f_total, rtol=1e-4, atol=1e-4)


def _assert_pixels_are_samples(f, g, img, st, sources=()):
    """Pixel ``(r, k)`` of ``img`` (every ``st``-th cell) is ``f.sample`` at that cell's centre, bit for bit."""
    for r in range(img.u.shape[0]):
        for k in range(img.u.shape[1]):
            x, y = (float(v) for v in g.center(st * k, st * r))
            s = f.sample(x, y, g, GOAL, sources)
            assert np.array_equal([img.u[r, k], img.fx[r, k], img.fy[r, k]], np.float32([s.u, *s.f_total])), (r, k)


@pytest.mark.parametrize("max_side", [None, 64])  # every cell; every 2nd cell
def test_every_image_pixel_is_the_sample_at_its_cell_centre_even_at_ties(max_side):
    """On a lattice of known cells (most cell centres are equally near two or four of them) every pixel is
    ``sample`` at the cell's centre, forces included: the image's nearest cell is the one the grid's search
    picks (the first of equally near cells in row-major order), not merely one as near."""
    g = OccupancyGrid((-1.3, 0.7, 8.7, 10.7), 0.1)  # an origin off the cell lattice: rounding in the distances
    lattice = [(g.x0 + 0.1 * (i + 0.5), g.y0 + 0.1 * (j + 0.5)) for i in range(8, 95, 4) for j in range(6, 97, 4)]
    g.mark_points(np.array(lattice + [(3.0, 3.0), (3.41, 6.77)]))  # and two cells off the lattice
    src = VirtualSource(ident=0, position=(4.0, 6.0), spawn_point=(4.0, 5.0), radius_m=1.0, gain=4.0,
                        influence_m=2.5, born_step=0)
    f = field(source_fmax_n=4.0)
    img = f.image(g, GOAL, (src,), max_side=max_side)
    st = 1 if max_side is None else math.ceil(max(g.nx, g.ny) / max_side)
    _assert_pixels_are_samples(f, g, img, st, (src,))
    ties = 0
    for r in range(img.u.shape[0]):
        for k in range(img.u.shape[1]):
            d = np.sort(np.hypot(*(g.occupied_centers - g.center(st * k, st * r)).T))
            ties += d[1] - d[0] < 1e-9 and d[0] < P.rho0_m + R
    assert ties > 0.2 * img.u.size  # the lattice makes ties common


def test_image_pixels_are_samples_with_several_overlapping_sources():
    """Sources that overlap, reach in from off the map, sit on a sampled cell's centre or reach no sample at all
    (saturating ones too): every pixel is still ``sample`` at its cell centre, before and after the map gains
    cells, and the sources never stay in the cached images."""
    g = OccupancyGrid((-1.3, 0.7, 11.3, 11.0), 0.1)  # 126 x 103 cells -> every 2nd cell
    rng = np.random.default_rng(12)
    g.mark_points(rng.uniform((0.0, 1.0), (10.0, 10.5), size=(40, 2)))

    def source(ident, position, gain, influence_m):
        return VirtualSource(ident=ident, position=position, spawn_point=position, radius_m=1.0, gain=gain,
                             influence_m=influence_m, born_step=0)

    on_sample = tuple(float(v) for v in g.center(2 * 20, 2 * 25))
    sources = (source(0, (4.0, 6.0), 4.0, 2.5), source(1, (5.23, 5.13), 2.0, 1.5), source(2, (-2.5, 3.03), 6.0, 2.0),
               source(3, on_sample, 3.0, 1.05), source(4, (30.0, 30.0), 4.0, 2.5))
    f = field(source_fmax_n=2.0)
    img = f.image(g, GOAL, sources, max_side=64)
    assert img.u.shape == (52, 63)
    _assert_pixels_are_samples(f, g, img, 2, sources)
    g.mark_points(rng.uniform((0.0, 1.0), (10.0, 10.5), size=(10, 2)))
    img = f.image(g, GOAL, sources[1:], max_side=64)
    _assert_pixels_are_samples(f, g, img, 2, sources[1:])
    plain, fresh = f.image(g, GOAL, max_side=64), field(source_fmax_n=2.0).image(g, GOAL, max_side=64)
    for a, b in ((plain.u, fresh.u), (plain.fx, fresh.fx), (plain.fy, fresh.fy)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("max_side", [None, 32])  # every cell; every 2nd cell
def test_image_pixels_are_samples_with_sources_reaching_to_any_fraction_of_a_cell(max_side):
    """Sources whose reach ends anywhere within a cell (random positions and influences) on every side: every
    pixel is ``sample`` at its cell centre, bit for bit."""
    g = OccupancyGrid((0.0, 0.0, 6.0, 5.0), 0.1)
    rng = np.random.default_rng(5)
    g.mark_points(rng.uniform((0.5, 0.5), (5.5, 4.5), size=(12, 2)))
    sources = tuple(VirtualSource(ident=i, position=tuple(rng.uniform((0.5, 0.5), (5.5, 4.5))), spawn_point=(0.0, 0.0),
                                  radius_m=1.0, gain=float(rng.uniform(1.0, 5.0)),
                                  influence_m=float(rng.uniform(0.3, 1.5)), born_step=0) for i in range(6))
    f = field()
    img = f.image(g, GOAL, sources, max_side=max_side)
    _assert_pixels_are_samples(f, g, img, 1 if max_side is None else 2, sources)


def test_image_source_reaches_the_samples_in_the_last_half_cell_of_its_reach():
    """A source's term reaches every pixel whose cell centre is within its reach, on every side of it (its box
    used to start at the first cell whose lower-left corner was within reach: the samples in the last half cell
    below and left of the source missed its term)."""
    src = VirtualSource(ident=0, position=(5.05, 5.05), spawn_point=(5.05, 5.05), radius_m=1.0, gain=4.0,
                        influence_m=0.97, born_step=0)  # reach 1.22 m; the cell centres 1.2 m away are within it
    f = field()
    img = f.image(empty_grid(), GOAL, (src,))
    for (x, y), (row, col) in (((5.05, 3.85), (38, 50)), ((3.85, 5.05), (50, 38)), ((5.05, 6.25), (62, 50)),
                               ((6.25, 5.05), (50, 62))):
        s = f.sample(x, y, empty_grid(), GOAL, (src,))
        assert s.u_src > 0.0
        assert img.u[row, col] == np.float32(s.u), (x, y)


def test_image_of_a_growing_map_is_kept_exact_cell_by_cell():
    """A map that gains cells between images (lattice ties, several batches of cells) gives the image a fresh
    field computes for the final map, and every pixel is still the sample at its cell centre."""
    g = OccupancyGrid((-1.3, 0.7, 8.7, 10.7), 0.1)
    lattice = [(g.x0 + 0.1 * (i + 0.5), g.y0 + 0.1 * (j + 0.5)) for i in range(8, 95, 4) for j in range(6, 97, 4)]
    rng = np.random.default_rng(9)
    f = field()
    for part in np.array_split(rng.permutation(np.array(lattice)), 5):
        g.mark_points(np.vstack([part, rng.uniform((-1.0, 1.0), (8.5, 10.5), size=(3, 2))]))
        img = f.image(g, GOAL, max_side=64)
    fresh = field().image(g, GOAL, max_side=64)
    for a, b in ((img.u, fresh.u), (img.fx, fresh.fx), (img.fy, fresh.fy)):
        np.testing.assert_array_equal(a, b)
    _assert_pixels_are_samples(f, g, img, 2)


def test_image_of_a_forgetting_map_follows_the_cells_it_clears():
    from ebapf_sim.sensors import Scan

    g = OccupancyGrid((0.0, 0.0, 6.0, 6.0), 0.1, forget=True)
    g.mark_points(np.array([(0.05 + 0.1 * i, 3.05) for i in range(10, 50, 3)] + [(3.05, 0.05 + 0.1 * j)
                                                                                   for j in range(5, 55, 2)]))
    f = field()
    before = f.image(g, GOAL).u.copy()
    n = g.n_occupied
    beam = Scan(origin=np.array([0.3, 3.05]), angles=np.array([0.0]), ranges=np.array([5.0]), hit=np.array([False]),
                points=np.array([[5.3, 3.05]]))
    g.integrate(beam)  # a beam along y = 3.05 clears the row of cells it crosses
    assert g.removed > 0 and g.n_occupied == n - g.removed
    img = f.image(g, GOAL)
    assert not np.array_equal(img.u, before)
    _assert_pixels_are_samples(f, g, img, 1)


def test_image_follows_map_changes():
    """The cached repulsion is recomputed when the map gains cells, and for another grid."""
    f = field()
    g = grid_with([[5.05, 5.05]])
    before = f.image(g, GOAL).u.copy()
    g.mark_points(np.array([[3.05, 3.05]]))
    after = f.image(g, GOAL).u
    assert after[30, 29] > before[30, 29]  # next to the new cell
    other = grid_with([[7.05, 7.05]])
    assert f.image(other, GOAL).u[70, 69] > before[70, 69]
