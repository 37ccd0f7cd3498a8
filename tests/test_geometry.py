"""Plane geometry helpers: points as float pairs and the one angle wrap."""

import math

import numpy as np
import pytest

from ebapf_sim.geometry import wrap_angle, xy


def test_xy_gives_python_floats():
    p = xy(np.array([1.5, -2.0, 9.0]))
    assert p == (1.5, -2.0) and all(type(v) is float for v in p)
    assert xy((3, 4)) == (3.0, 4.0)


@pytest.mark.parametrize(("theta", "wrapped"), [
    (0.0, 0.0), (math.pi, -math.pi), (-math.pi, -math.pi), (3 * math.pi / 2, -math.pi / 2),
    (-3 * math.pi / 2, math.pi / 2), (7.0, 7.0 - 2 * math.pi), (-0.25, -0.25)])
def test_wrap_angle_scalars(theta, wrapped):
    assert wrap_angle(theta) == pytest.approx(wrapped, abs=1e-12)


def test_wrap_angle_arrays_in_range_and_same_direction():
    theta = np.random.default_rng(0).uniform(-50.0, 50.0, 1000)
    w = wrap_angle(theta)
    assert np.all((w >= -math.pi) & (w < math.pi))
    np.testing.assert_allclose(np.cos(w), np.cos(theta), atol=1e-9)
    np.testing.assert_allclose(np.sin(w), np.sin(theta), atol=1e-9)
    assert [wrap_angle(float(t)) for t in theta[:20]] == list(w[:20])  # scalars and arrays agree exactly
