"""Occupancy grid integration."""

import math

import numpy as np
import pytest

from ebapf_sim.grid import OccupancyGrid
from ebapf_sim.sensors import RangeSensor
from tests.conftest import box_world


def test_cells_and_centres():
    g = OccupancyGrid((0.0, 0.0, 2.0, 1.0), 0.1)
    assert g.shape == (10, 20)
    ix, iy = g.cell_of(np.array([[0.0, 0.0], [0.15, 0.95], [2.0, 1.0]]))
    np.testing.assert_array_equal(ix, [0, 1, 19])
    np.testing.assert_array_equal(iy, [0, 9, 9])
    np.testing.assert_allclose(g.center(1, 9), [0.15, 0.95])


def test_integrate_marks_only_hit_cells_and_counts_new_ones():
    w = box_world([[(6, 4), (7, 4), (7, 6), (6, 6)]], start=(3.0, 5.0), goal=(9.0, 9.0))
    sen = RangeSensor(rays=1, range_m=5.0, fov_deg=1.0, noise_std_m=0.0, edges=w.edges(), bounds=w.bounds)
    g = OccupancyGrid(w.bounds, 0.1)
    scan = sen.scan(np.array([3.0, 5.05]), 0.0)
    assert g.integrate(scan) == 1
    assert g.occ.sum() == 1
    assert g.occ[50, 60]  # hit at (6.0, 5.05): cell ix=60, iy=50
    assert g.integrate(scan) == 0  # nothing new
    assert g.version == 1
    np.testing.assert_allclose(g.occupied_centers, [[6.05, 5.05]])


def test_grid_only_holds_what_was_seen():
    w = box_world([[(6, 4), (7, 4), (7, 6), (6, 6)]], start=(3.0, 5.0), goal=(9.0, 9.0))
    sen = RangeSensor(rays=36, range_m=2.0, fov_deg=360.0, noise_std_m=0.0, edges=w.edges(), bounds=w.bounds)
    g = OccupancyGrid(w.bounds, 0.1)
    g.integrate(sen.scan(np.array([3.0, 5.0]), 0.0))
    assert g.n_occupied == 0  # everything is more than 2 m away: unknown counts as free
    g.integrate(sen.scan(np.array([5.0, 5.0]), 0.0))
    assert g.n_occupied > 0
    c = g.occupied_centers
    assert np.all(np.abs(c[:, 0] - 6.05) < 0.06)  # only the obstacle's near face is known


def test_window_search():
    g = OccupancyGrid((0.0, 0.0, 10.0, 10.0), 0.1)
    g.mark_points(np.array([[5.05, 5.05], [9.95, 9.95]]))
    near = g.window(5.5, 5.0, 1.0)
    np.testing.assert_allclose(near, [[5.05, 5.05]])
    assert g.window(1.0, 1.0, 1.0).shape == (0, 2)
    d = math.hypot(9.95 - 9.0, 9.95 - 9.0)
    assert g.window(9.0, 9.0, d + 0.1).shape[0] == 1


def test_line_clearance_is_the_distance_from_the_segment():
    g = OccupancyGrid((0.0, 0.0, 10.0, 10.0), 0.1)
    assert g.line_clearance((1.0, 1.0), (4.0, 1.0), 2.0) == 2.0  # nothing known: the cap
    g.mark_points(np.array([[3.05, 2.05], [6.05, 1.05]]))
    assert g.line_clearance((1.05, 1.05), (4.05, 1.05), 5.0) == pytest.approx(1.0)  # abeam: perpendicular
    assert g.line_clearance((1.05, 1.05), (2.05, 1.05), 5.0) == pytest.approx(math.hypot(1.0, 1.0))  # an end
    assert g.line_clearance((1.05, 1.05), (4.05, 1.05), 0.5) == 0.5  # capped
    assert g.line_clearance((3.05, 1.05), (3.05, 1.05), 5.0) == pytest.approx(1.0)  # a point


def test_line_clearance_agrees_with_a_densely_sampled_segment():
    rng = np.random.default_rng(5)
    for _ in range(40):
        g = OccupancyGrid((0.0, 0.0, 10.0, 10.0), 0.1)
        g.mark_points(rng.uniform(1.0, 9.0, size=(int(rng.integers(1, 30)), 2)))
        a, b = rng.uniform(2.0, 8.0, 2), rng.uniform(2.0, 8.0, 2)
        cap = float(rng.uniform(0.5, 3.0))
        t = np.linspace(0.0, 1.0, 4001)[:, None]
        pts = a * (1.0 - t) + b * t
        c = g.occupied_centers
        dense = float(np.sqrt(((pts[:, None, :] - c[None]) ** 2).sum(-1).min()))
        assert g.line_clearance(a, b, cap) == pytest.approx(min(cap, dense), abs=float(np.hypot(*(b - a))) / 4000)


def test_nearest_is_the_argmin_over_the_window_exactly():
    rng = np.random.default_rng(8)
    for _ in range(60):
        g = OccupancyGrid((0.0, 0.0, 10.0, 10.0), 0.1)
        g.mark_points(rng.uniform(0.0, 10.0, size=(int(rng.integers(0, 60)), 2)))
        if rng.random() < 0.3:  # ties: cells symmetric about the query point
            g.mark_points(np.array([[4.05, 5.05], [6.05, 5.05], [5.05, 4.05], [5.05, 6.05]]))
        x, y = (5.05, 5.05) if rng.random() < 0.3 else rng.uniform(-0.5, 10.5, 2)
        r = float(rng.uniform(0.1, 3.0))
        cand = g.window(x, y, r)
        got = g.nearest(x, y, r)
        if cand.shape[0] == 0:
            assert got is None
            continue
        d2 = (cand[:, 0] - x) ** 2 + (cand[:, 1] - y) ** 2
        k = int(np.argmin(d2))
        assert got == (float(d2[k]), float(cand[k, 0]), float(cand[k, 1]))


def test_nearest_sees_cells_cleared_from_the_map():
    g = OccupancyGrid((0.0, 0.0, 10.0, 10.0), 0.1)
    g.mark_points(np.array([[5.05, 5.05], [6.05, 5.05]]))
    assert g.nearest(5.0, 5.0, 2.0)[1:] == pytest.approx((5.05, 5.05))
    g.occ[50, 50] = False  # read from the map every call: nothing to invalidate
    assert g.nearest(5.0, 5.0, 2.0)[1:] == pytest.approx((6.05, 5.05))


def test_integrate_appends_new_cells_once_in_flat_order_and_grows():
    g = OccupancyGrid((0.0, 0.0, 100.0, 100.0), 0.1)
    rng = np.random.default_rng(3)
    seen: list[int] = []
    for _ in range(30):
        pts = rng.uniform(0.0, 100.0, size=(40, 2))
        pts[5] = pts[0]  # a duplicate within one scan
        hit = rng.random(40) < 0.8
        n = pts.shape[0]
        scan_flat = (pts[hit] * (1.0 / 0.1)).astype(np.intp) @ np.array([1, g.nx])
        fresh = sorted(set(scan_flat.tolist()) - set(seen))
        from ebapf_sim.sensors import Scan

        added = g.integrate(Scan(origin=np.zeros(2), angles=np.zeros(n), ranges=np.zeros(n), hit=hit, points=pts))
        assert added == len(fresh)
        seen.extend(fresh)
    assert g.n_occupied == len(seen) > 256  # grew past its first allocation
    iy, ix = np.divmod(np.array(seen), g.nx)
    np.testing.assert_array_equal(g.occupied_centers, g.center(ix, iy))
    assert g.occ.sum() == len(seen)
    assert g.bbox == (int(iy.min()), int(iy.max()) + 1, int(ix.min()), int(ix.max()) + 1)
