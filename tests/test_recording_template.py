"""Templates log exactly what the archetype built from scratch would; surface heights per batch match per step."""

from __future__ import annotations

import numpy as np
import rerun as rr

from ebapf_sim.recording.style import FieldGeometry
from ebapf_sim.recording.template import Template


def _logged(batches) -> dict[str, object]:
    return {b.component_descriptor().component: (b.component_descriptor(), b.as_arrow_array()) for b in batches}


def _same(got, want) -> None:
    g, w = _logged(got), _logged(want)
    assert list(g) == list(w)
    for name in w:
        assert g[name][0] == w[name][0], name
        assert g[name][1].equals(w[name][1]), name


def test_template_batches_equal_the_archetype_built_anew():
    rng = np.random.default_rng(3)
    q0, q1 = (rng.integers(0, 256, (7, 9), dtype=np.uint8) for _ in range(2))
    depth = Template(rr.DepthImage(q0, meter=8.5, colormap="viridis", depth_range=[0, 255], draw_order=-20))
    _same(depth.batches(buffer=q1.tobytes()),
          rr.DepthImage(q1, meter=8.5, colormap="viridis", depth_range=[0, 255], draw_order=-20).as_component_batches())
    v = rng.normal(size=(5, 3)).astype(np.float32)
    c = rng.integers(0, 256, (5, 3), dtype=np.uint8)
    mesh = Template(rr.Mesh3D.from_fields(vertex_positions=np.zeros((5, 3), np.float32), vertex_colors=c[::-1]))
    _same(mesh.batches(vertex_positions=v, vertex_colors=c),
          rr.Mesh3D.from_fields(vertex_positions=v, vertex_colors=c).as_component_batches())
    log = Template(rr.TextLog("", level=rr.TextLogLevel.WARN))
    _same(log.batches(text="equilibrium at (1.00, 2.00)"),
          rr.TextLog("equilibrium at (1.00, 2.00)", level=rr.TextLogLevel.WARN).as_component_batches())
    pts = Template(rr.Points2D([(0.0, 0.0)], radii=0.12, colors=[(230, 60, 230, 255)], draw_order=35, labels=[""]))
    _same(pts.batches(positions=[(1.0, 2.0), (3.0, 4.0)], labels=["source 1", "source 2"]),
          rr.Points2D([(1.0, 2.0), (3.0, 4.0)], radii=0.12, colors=[(230, 60, 230, 255)], draw_order=35,
                      labels=["source 1", "source 2"]).as_component_batches())


def test_template_leaves_its_own_batches_unchanged():
    t = Template(rr.TextLog("first", level=rr.TextLogLevel.INFO))
    t.batches(text="second")
    _same(t.batches(), rr.TextLog("first", level=rr.TextLogLevel.INFO).as_component_batches())


def test_heights_at_matches_the_per_point_rule_inside_and_outside_the_image():
    g = FieldGeometry((6, 8), -1.0, 2.0, 0.25, 30.0)
    q = np.arange(48, dtype=np.uint8).reshape(6, 8) * 5
    xy = np.array([[-1.0, 2.0], [-0.99, 2.01], [0.9, 3.1], [5.0, 9.0], [-3.0, -4.0], [-1.2, 2.2], [0.74999, 3.49]])
    want = []
    for x, y in xy:  # the rule the recorder applied step by step before: truncate, clamp to the image
        ix = min(max(int((x - g.x0) / g.cell), 0), 7)
        iy = min(max(int((y - g.y0) / g.cell), 0), 5)
        want.append(float(q[iy, ix]) * g.z_per_level)
    assert g.heights_at(q, xy).tolist() == want
