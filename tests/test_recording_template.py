"""Templates and column builders give exactly what the archetypes built from scratch would; surface heights per
batch match per step."""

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


def _rows(column) -> list:
    """A send_columns column's rows, each as the arrow array one log call would have held."""
    arr = column.as_arrow_array()
    return [arr[i].values for i in range(len(arr))]


def _column_rows(columns) -> dict[str, tuple[object, list]]:
    return {c.component_descriptor().component: (c.component_descriptor(), _rows(c)) for c in columns}


def test_template_columns_hold_on_each_row_what_batches_logs_for_it():
    """Each row of Template.columns is what Template.batches gives for that row's fields."""
    pts = Template(rr.Points2D([(0.0, 0.0)], radii=0.12, colors=[(230, 60, 230, 255)], draw_order=35, labels=[""]))
    rows = [{"positions": [(1.0, 2.0)], "labels": ["source 1"]},
            {"positions": [(3.0, 4.0), (5.0, 6.0)], "labels": ["source 2", "source 3"]}]
    lengths = np.array([1, 2])
    cols = pts.columns(2, positions=([p for r in rows for p in r["positions"]], lengths),
                       labels=([s for r in rows for s in r["labels"]], lengths))
    log = Template(rr.TextLog("", level=rr.TextLogLevel.INFO))
    events = [{"text": "contact at (1.00, 2.00)", "level": rr.TextLogLevel.ERROR},
              {"text": "goal_reached at (3.00, 4.00)", "level": rr.TextLogLevel.INFO}]
    for template, columns, fields in ((pts, cols, rows),
                                      (log, log.columns(2, text=[e["text"] for e in events],
                                                        level=[e["level"] for e in events]), events)):
        got = _column_rows(columns)
        for i, row in enumerate(fields):
            want = _logged(template.batches(**row))
            assert list(got) == list(want)
            for name, (descr, array) in want.items():
                assert got[name][0] == descr, name
                assert got[name][1][i].equals(array), (name, i)


def test_direct_columns_equal_the_archetypes_own():
    """recording.columns builds the same arrow arrays, of the same types, as rerun's Archetype.columns."""
    from ebapf_sim.recording import columns as col
    from ebapf_sim.recording.style import VIRIDIS_RGBA32

    rng = np.random.default_rng(4)
    xy, xyz, v = rng.normal(size=(7, 2)), rng.normal(size=(5, 3)), rng.normal(size=6)
    lengths = np.array([3, 0, 4])

    def same(got, want):
        g, w = got.as_arrow_array(), want.as_arrow_array()
        gd, wd = got.component_descriptor(), want.component_descriptor()
        assert (gd.archetype, gd.component, gd.component_type) == (wd.archetype, wd.component, wd.component_type)
        assert g.type == w.type and g.equals(w)

    [want] = rr.Points2D.columns(positions=xy).partition(lengths)
    same(col.pairs(rr.Points2D.descriptor_positions(), xy, lengths), want)
    [want] = rr.Points2D.columns(positions=xy)
    same(col.pairs(rr.Points2D.descriptor_positions(), xy), want)
    arrows = {c.component_descriptor().component: c for c in rr.Arrows2D.columns(origins=xy, vectors=xy[::-1])}
    origins, vectors = arrows["Arrows2D:origins"], arrows["Arrows2D:vectors"]
    same(col.pairs(rr.Arrows2D.descriptor_origins(), xy), origins)
    same(col.pairs(rr.Arrows2D.descriptor_vectors(), xy[::-1]), vectors)
    [want] = rr.Points3D.columns(positions=xyz)
    same(col.triples(rr.Points3D.descriptor_positions(), xyz), want)
    [want] = rr.Scalars.columns(scalars=v)
    same(col.scalars(rr.Scalars.descriptor_scalars(), v), want)
    a, b = xy[:6], rng.normal(size=(6, 2))
    strips = np.stack([a, b], axis=1)
    [want] = rr.LineStrips2D.columns(strips=strips)
    same(col.segments(rr.LineStrips2D.descriptor_strips(), col.owned(strips, np.float32)), want)
    origins, ends = rng.normal(size=(3, 2)), rng.normal(size=(3, 4, 2))
    beams = np.stack([np.broadcast_to(origins[:, None], ends.shape), ends], axis=2).reshape(-1, 2, 2)
    [want] = rr.LineStrips2D.columns(strips=beams).partition([4, 4, 4])
    same(col.rays(rr.LineStrips2D.descriptor_strips(), col.owned(beams, np.float32), 3, 4), want)
    rgba = VIRIDIS_RGBA32[[0, 40, 255]]
    for got, want in ((col.pair_values(xy), rr.components.Vector2DBatch(xy)),
                      (col.triple_values(xyz), rr.components.Position3DBatch(xyz)),
                      (col.colours(rgba), rr.components.ColorBatch(rgba))):
        assert got.type == want.as_arrow_array().type and got.equals(want.as_arrow_array())
    steps, times = np.array([0, 1, 5, 9]), np.array([0.0, 0.05, 0.25, 0.4500000001])
    got = col.time_columns(steps, times)
    want = [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=times)]
    for g, w in zip(got, want, strict=True):
        assert g.timeline_name() == w.timeline_name()
        assert g.as_arrow_array().type == w.as_arrow_array().type and g.as_arrow_array().equals(w.as_arrow_array())


def test_polylines_equal_the_archetypes_strips():
    from ebapf_sim.recording import columns as col

    rng = np.random.default_rng(5)
    lines = [rng.normal(size=(k, 2)) for k in (4, 7, 2)]
    [want] = [b for b in rr.LineStrips2D(lines).as_component_batches()
              if b.component_descriptor().component == "LineStrips2D:strips"]
    got = col.polylines2d(rr.LineStrips2D.descriptor_strips(), lines)
    assert got.component_descriptor() == want.component_descriptor()
    assert got.as_arrow_array().equals(want.as_arrow_array())


def test_packed_surface_colours_are_rerun_s_conversion_of_the_rgb_ones():
    from ebapf_sim.recording.style import VIRIDIS_LUT, VIRIDIS_RGBA32

    levels = np.arange(256)
    assert rr.components.ColorBatch(VIRIDIS_RGBA32[levels]).as_arrow_array().equals(
        rr.components.ColorBatch(VIRIDIS_LUT[levels]).as_arrow_array())
