"""Range sensor against exact geometry and against pymunk's ray queries."""

import math

import numpy as np
import pytest

from ebapf_sim.physics import Simulation
from ebapf_sim.sensors import RangeSensor, beam_angles
from tests.conftest import box_world


def sensor_for(world, **kw):
    s = world.sensor
    args = dict(rays=s.rays, range_m=s.range_m, fov_deg=s.fov_deg, noise_std_m=s.noise_std_m)
    args.update(kw)
    return RangeSensor(**args, edges=world.edges(), bounds=world.bounds)


def test_beam_angles_full_circle_and_fov():
    a = beam_angles(36, 360.0)
    assert a.shape == (36,)
    np.testing.assert_allclose(np.diff(a), 2 * math.pi / 36)
    assert a[0] == pytest.approx(-math.pi)
    b = beam_angles(5, 90.0)
    np.testing.assert_allclose(b, np.radians([-45, -22.5, 0, 22.5, 45]))
    with pytest.raises(ValueError):
        beam_angles(0, 360.0)


def test_exact_ranges_in_a_box():
    w = box_world(start=(3.0, 4.0), goal=(8.0, 8.0))
    sen = sensor_for(w, rays=4, range_m=20.0)
    scan = sen.scan(np.array([3.0, 4.0]), 0.0)
    # beams at -180, -90, 0, 90 degrees -> walls at x=0, y=0, x=10, y=10
    np.testing.assert_allclose(scan.ranges, [3.0, 4.0, 7.0, 6.0], atol=1e-12)
    assert scan.hit.all()
    np.testing.assert_allclose(scan.points[2], [10.0, 4.0], atol=1e-12)


def test_diagonal_hit_on_a_square():
    sq = [(5, 5), (7, 5), (7, 7), (5, 7)]
    w = box_world([sq], start=(2.0, 2.0), goal=(9.0, 1.0))
    sen = sensor_for(w, rays=1, fov_deg=10.0, range_m=10.0)
    scan = sen.scan(np.array([2.0, 2.0]), math.pi / 4)
    assert scan.hit[0]
    assert scan.ranges[0] == pytest.approx(3.0 * math.sqrt(2), abs=1e-12)


def test_misses_beyond_range():
    w = box_world(start=(5.0, 5.0))
    scan = sensor_for(w, rays=8, range_m=3.0).scan(np.array([5.0, 5.0]), 0.0)
    assert not scan.hit.any()
    np.testing.assert_allclose(scan.ranges, 3.0)


def test_matches_pymunk_segment_query(world_of):
    w = world_of("paper_complex")
    sim = Simulation(w, dt=0.05, substeps=5)
    sen = sensor_for(w, rays=72)
    rng = np.random.default_rng(0)
    n = 0
    while n < 25:
        p = rng.uniform([0.5, 0.5], [19.5, 19.5])
        if w.clearance(p) < 0.05:
            continue
        n += 1
        scan = sen.scan(p, rng.uniform(-math.pi, math.pi))
        for k in range(scan.angles.shape[0]):
            end = p + sen.range_m * np.array([math.cos(scan.angles[k]), math.sin(scan.angles[k])])
            oracle = sim.raycast(p, end)
            assert scan.hit[k] == (oracle is not None)
            if oracle is not None:
                assert abs(scan.ranges[k] - oracle[0]) < 1e-9
                np.testing.assert_allclose(scan.points[k], oracle[1], atol=1e-9)


def test_rays_never_hit_the_robot(world_of):
    w = world_of("paper_collinear")
    sim = Simulation(w, dt=0.05, substeps=5)
    p = sim.position
    for ang in np.linspace(-math.pi, math.pi, 16, endpoint=False):
        end = p + 0.1 * np.array([math.cos(ang), math.sin(ang)])
        assert sim.raycast(p, end) is None  # the robot's own disc is filtered out


def test_noise_is_seeded_and_has_the_right_spread():
    w = box_world(start=(5.0, 5.0))
    sen = sensor_for(w, rays=360, range_m=20.0, noise_std_m=0.05)
    p = np.array([5.0, 5.0])
    clean = sensor_for(w, rays=360, range_m=20.0).scan(p, 0.0).ranges
    a = sen.scan(p, 0.0, np.random.default_rng(1)).ranges
    b = sen.scan(p, 0.0, np.random.default_rng(1)).ranges
    np.testing.assert_array_equal(a, b)
    err = a - clean
    assert abs(err.mean()) < 0.01
    assert 0.04 < err.std() < 0.06


def test_sorted_kernel_equals_all_pairs_kernel():
    from ebapf_sim.geometry import cast_rays_sorted
    from tests.oracles import cast_rays

    rng = np.random.default_rng(9)
    for _ in range(50):
        a = rng.uniform(-3, 3, size=(40, 2))
        d = rng.uniform(-1.5, 1.5, size=(40, 2))
        n = int(rng.integers(1, 90))
        ang = np.sort(rng.uniform(-math.pi, math.pi, n))
        dirs = np.column_stack([np.cos(ang), np.sin(ang)])
        a[0] = a[1]
        d[0] = 0.0  # a degenerate (zero-length) segment never hits
        origin = rng.uniform(-0.5, 0.5, 2)
        r1, h1 = cast_rays(origin, dirs, a, d, 2.5)
        r2, h2 = cast_rays_sorted(origin, dirs, ang, a, d, 2.5)
        np.testing.assert_array_equal(h1, h2)
        np.testing.assert_array_equal(r1, r2)  # the same arithmetic: bit for bit
        keep = np.flatnonzero(rng.random(40) < 0.5).astype(np.int32)  # only some segments (a bucket)
        r3, h3 = cast_rays_sorted(origin, dirs, ang, a, d, 2.5, idx=keep)
        r4, h4 = cast_rays(origin, dirs, a[keep], d[keep], 2.5)
        np.testing.assert_array_equal(h3, h4)
        np.testing.assert_array_equal(r3, r4)


def test_edge_index_casts_unsorted_directions(world_of):
    from ebapf_sim.geometry import EdgeIndex
    from tests.oracles import cast_rays

    w = world_of("cluttered")
    idx = EdgeIndex(w.edges(), reach_m=3.0, bounds=w.bounds)
    rng = np.random.default_rng(6)
    for p in rng.uniform([0.5, 0.5], [19.5, 19.5], size=(20, 2)):
        ang = rng.uniform(-math.pi, math.pi, 50)
        dirs = np.column_stack([np.cos(ang), np.sin(ang)])
        r1, h1 = idx.cast(p, dirs, 3.0)
        r2, h2 = cast_rays(p, dirs, idx.a, idx.d, 3.0)
        np.testing.assert_array_equal(h1, h2)
        np.testing.assert_array_equal(r1, r2)


@pytest.mark.slow
def test_kernels_run_without_a_writable_cache_directory(tmp_path):
    """No cache directory numba could write: the kernels are compiled in the process and give the same ranges."""
    import os
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    code = ("import numpy as np; from ebapf_sim.geometry import cast_rays_sorted, _cast_kernel;"
            "a = np.array([[1.0, -1.0]]); d = np.array([[0.0, 2.0]]); ang = np.array([0.0]);"
            "r, h = cast_rays_sorted(np.zeros(2), np.array([[1.0, 0.0]]), ang, a, d, 3.0);"
            "print(r[0], bool(h[0]), _cast_kernel._cache.__class__.__name__)")
    blocked = tmp_path / "file"
    blocked.write_text("")  # a file, so no directory can be made below it
    env = {**os.environ, "PYTHONPATH": root, "NUMBA_CACHE_DIR": str(blocked / "cache"),
           "NUMBA_CACHE_LOCATOR_CLASSES": "UserProvidedCacheLocator"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["1.0", "True", "NullCache"]


def test_edge_index_buckets_hold_every_reachable_edge(world_of):
    from ebapf_sim.geometry import EdgeIndex

    w = world_of("cluttered")
    edges = w.edges()
    idx = EdgeIndex(edges, reach_m=3.0, bounds=w.bounds)
    rng = np.random.default_rng(2)
    a, b = edges[:, 0], edges[:, 1]
    for p in rng.uniform([0, 0], [20, 20.1], size=(200, 2)):
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
        dist = np.hypot(*(a + t[:, None] * ab - p).T)
        must = set(np.flatnonzero(dist <= 3.0).tolist())
        assert must <= set(idx.bucket_edges(*p).tolist())
