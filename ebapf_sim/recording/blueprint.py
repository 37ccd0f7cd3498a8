"""The viewer layout embedded in every recording."""

from __future__ import annotations

from collections.abc import Sequence

import rerun.blueprint as rrb

from ebapf_sim.recording.style import FLEET_ROOT, METRIC_LABELS, METRICS, entity_path, join_path


def build_blueprint(roots: Sequence[str], bounds: Sequence[float],
                    view: Sequence[float] | None = None, *, trail_map: bool = True) -> rrb.Blueprint:
    """The layout embedded in every file.

    A 2D world view (world, map, field image and gradient, robot, path, scan, forces, sources) of
    every root overlaid, y up, framing ``view`` (default: the world's ``bounds``); a 3D view of each
    root's potential surface over the bounds; the metrics; the event log. The robots of a
    ``[[robots]]`` world (roots ``robots/K``) share one 2D view, which shows robot 0's field image (the others'
are in the file, hidden), and have no 3D view. ``trail_map``:
    the map's cells accumulate up to the cursor (a hits-only map logs only new cells; a forgetting map
    logs snapshots, shown latest-at).
    """
    fleet = bool(roots) and all(FLEET_ROOT.fullmatch(r) for r in roots)
    xmin, ymin, xmax, ymax = bounds if view is None else view
    m = 0.03 * max(xmax - xmin, ymax - ymin)
    trail = rrb.VisibleTimeRanges(timeline="step", start=rrb.TimeRangeBoundary.infinite(),
                                  end=rrb.TimeRangeBoundary.cursor_relative(seq=0))
    contents = ["/world/**"] if fleet else []
    for r in roots:
        if fleet:  # every robot, and robot 0's field (each robot's own field overlaid would hide the scene)
            field = [f"/{r}/field/potential", f"/{r}/field/gradient"] if r == roots[0] else []
            contents += [f"/{r}", f"/{r}/path", f"/{r}/scan/**", f"/{r}/forces/**", f"/{r}/start", f"/{r}/goal",
                         f"/{r}/map/**", *field, f"/{r}/sources/**", f"/{r}/controller/**"]
        else:
            contents += [join_path(r, "world/**"), join_path(r, "map/**"), join_path(r, "field/potential"),
                         join_path(r, "field/gradient"), join_path(r, "robot/**"), join_path(r, "sources/**"),
                         join_path(r, "controller/**"), join_path(r, "robots/**")]  # robots/: a fleet's, in compare
    trailed = ("path", "occupancy") if trail_map else ("path",)
    world = rrb.Spatial2DView(
        name="World", origin="/", contents=contents, background=[25, 25, 25],
        visual_bounds=rrb.VisualBounds2D(x_range=[xmin - m, xmax + m], y_range=[-(ymax + m), -(ymin - m)]),
        overrides={entity_path(k, r): trail for r in roots for k in trailed})
    xmin, ymin, xmax, ymax = bounds
    cx, cy, span = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax), max(xmax - xmin, ymax - ymin)
    surfaces = [rrb.Spatial3DView(
        name=f"Potential surface {r}".strip(), origin=entity_path("surface", r), background=[25, 25, 25],
        eye_controls=rrb.EyeControls3D(position=[xmin - 0.1 * span, ymin - 0.6 * span, 0.55 * span],
                                       look_target=[cx, cy, 0.0], eye_up=[0.0, 0.0, 1.0]))
        for r in roots]
    if len(roots) == 1:
        metrics = rrb.TimeSeriesView(name="Metrics", origin="/", contents=[join_path(roots[0], "metrics/**")])
    else:  # one plot per metric, every run in it
        metrics = rrb.Tabs(*[rrb.TimeSeriesView(name=METRIC_LABELS[m], origin="/",
                                                contents=[entity_path(m, r) for r in roots]) for m in METRICS])
    shown = ["loglevel", "body"] if len(roots) == 1 else ["entitypath", "loglevel", "body"]
    events = rrb.TextLogView(name="Events", origin="/", contents=[entity_path("events", r) for r in roots],
                             columns=rrb.archetypes.TextLogColumns(text_log_columns=shown))
    if fleet:
        right = rrb.Vertical(metrics, events, row_shares=[3, 2])
    else:
        right = rrb.Vertical(surfaces[0] if len(surfaces) == 1 else rrb.Tabs(*surfaces), metrics, events,
                             row_shares=[4, 3, 2])
    return rrb.Blueprint(rrb.Horizontal(world, right, column_shares=[3, 2]), collapse_panels=True)
