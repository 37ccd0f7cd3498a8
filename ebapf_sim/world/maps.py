"""Worlds from published grid maps (MovingAI ``.map``, ROS ``map_server`` ``.yaml``): :func:`import_map`.

The conversion is exact: the obstacles are the union of the blocked cells (plus the filled pockets,
below) as shapely polygons, merged, with every collinear vertex removed (computed on the integer
cell lattice, so walls stay on the cell edges); a wall region that encloses rooms is one polygon
whose holes are the rooms. The world's bounds are the map's extent (their border is a wall). The
obstacles' area equals the blocked cells' area plus the filled cells' area (both reported in the
:class:`MapImport`).

Pocket filling. Free cells form regions of edge-adjacent cells (two cells touching at a corner
meet at a point, which no disc passes). One region is kept: the one holding the start when a start
is given (the goal must be in it and reachable by the robot's disc), else the one holding the
largest *piece*: the largest set of cell centres where the robot's disc fits, edge-adjacent ones
joined (the robot's configuration space sampled at the cell centres; see :func:`import_map`). Every
other region is unreachable from it and becomes obstacle. Parts of the kept region too narrow for
the robot stay free (the sensor sees them as they are). A robot narrower than a cell passes every
passage of a free region (each is at least a cell wide); a wider one is checked against the free
space shrunk by its radius.

Robot, sensor and placement. The robot's radius defaults to a quarter of a MovingAI cell (so a
one-cell passage is twice its diameter) and to a TurtleBot3 Burger's 0.105 m on a ROS map; the
sensor defaults to the project's (:class:`SensorSpec`). Start and goal are given in metres, or are
the cell centres of a MovingAI ``.scen`` line, or are drawn as seeded pairs (:func:`import_map`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry.polygon import orient

from ebapf_sim.world.loader import load_world, world_from_dict
from ebapf_sim.world.mapfiles import MAP_SUFFIXES, GridMap, read_grid_map, read_scen
from ebapf_sim.world.spec import EPS_M, SensorSpec, WorldError, WorldSpec

__all__ = ["MOVINGAI_RADIUS_CELLS", "PAIR_SEPARATION", "TURTLEBOT3_RADIUS_M", "MapImport", "import_map",
           "is_map_file", "open_world"]

MOVINGAI_RADIUS_CELLS = 0.25
"""Default robot radius on a MovingAI map, in cells: a one-cell passage is twice the robot's diameter."""
TURTLEBOT3_RADIUS_M = 0.105
"""Default robot radius on a ROS map (m): a TurtleBot3 Burger."""
PAIR_SEPARATION = 0.5
"""Seeded start and goal are at least this fraction of the diagonal of the free region's bounding box apart."""
_PAIR_ATTEMPTS = 64  # start draws per pair before giving up on finding a distant goal


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class MapImport:
    """The result of :func:`import_map`.

    Attributes:
        grid: the map as read.
        worlds: one validated world per start/goal pair (one unless ``pairs`` > 1).
        blocked_area_m2: area of the map's blocked cells.
        filled_area_m2: area of the free cells filled as unreachable pockets.
        filled_regions: number of free regions filled.
        obstacle_area_m2: area of the obstacle polygons (``blocked_area_m2 + filled_area_m2``, exactly
            up to float rounding).
    """

    grid: GridMap
    worlds: tuple[WorldSpec, ...]
    blocked_area_m2: float
    filled_area_m2: float
    filled_regions: int
    obstacle_area_m2: float


def is_map_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` names a grid map (by its suffix: ``.map``, ``.yaml``, ``.yml``)."""
    return Path(os.fspath(path)).suffix.lower() in MAP_SUFFIXES


def open_world(path: str | os.PathLike, *, start: tuple[float, float] | None = None,
               goal: tuple[float, float] | None = None, scen: str | os.PathLike | None = None,
               index: int | None = None, seed: int = 0, cell_m: float | None = None,
               radius_m: float | None = None, rays: int | None = None, range_m: float | None = None) -> WorldSpec:
    """One world from a file: a world file is loaded as it is, a grid map is imported.

    Args:
        path: a world file (``.toml``) or a grid map (``.map``, ``.yaml``, ``.yml``).
        start, goal, scen, index, cell_m, radius_m, rays, range_m: the map's options, as in
            :func:`import_map`; they are an error with a world file.
        seed: for a map without ``start``/``goal`` or ``scen``: the seed of its one drawn pair.

    Raises:
        WorldError: a bad file or option.
    """
    source = os.fspath(path)
    if is_map_file(source):
        pairs = None if start is not None or goal is not None or scen is not None else 1
        return import_map(source, start=start, goal=goal, scen=scen, index=index, pairs=pairs, seed=seed,
                          cell_m=cell_m, radius_m=radius_m, rays=rays, range_m=range_m).worlds[0]
    options = {"start": start, "goal": goal, "scen": scen, "index": index, "cell_m": cell_m,
               "radius_m": radius_m, "rays": rays, "range_m": range_m}
    for key, value in options.items():
        if value is not None:
            raise WorldError(source, key, f"only for grid maps ({', '.join(MAP_SUFFIXES)}), not a world file")
    return load_world(source)


def import_map(path: str | os.PathLike, *, start: tuple[float, float] | None = None,
               goal: tuple[float, float] | None = None, scen: str | os.PathLike | None = None,
               index: int | None = None, pairs: int | None = None, seed: int = 0, cell_m: float | None = None,
               radius_m: float | None = None, rays: int | None = None, range_m: float | None = None) -> MapImport:
    """Turn a grid map into worlds (see the module docstring for the rules).

    Give exactly one placement: ``start`` and ``goal`` (m, in the map's frame), or ``scen`` and ``index``
    (scenario ``index``, 0-based, of a MovingAI ``.scen`` file: its start and goal cell centres), or
    ``pairs``: that many seeded start/goal pairs. Pair ``k`` is drawn with
    ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(k,)))`` (so the first pairs do not depend
    on how many are asked for) among the cell centres of the largest piece of the free space (the
    largest 4-connected set of cell centres where the robot's disc, inflated as the optimal-path
    reference inflates it, ``optimal.inflation_radius``, fits) whose clearance (free distance around
    the disc, ``WorldSpec.clearance``) is at least the robot's radius, i.e. one robot diameter from the
    centre to every wall; the goal is at least :data:`PAIR_SEPARATION` of the diagonal of the bounding
    box of the piece's cell centres from the start, so that the pair crosses the map. The straight step
    between edge-adjacent centres keeps the clearance of its ends, so every pair is connected for the
    robot and for the optimal-path reference. Clearances at the centres are exact (a distance
    transform on the half-cell lattice).

    Args:
        path: the map file.
        start, goal: explicit placement (m).
        scen, index: a MovingAI scenario file and the scenario's 0-based index.
        pairs: number of seeded pairs (one world each, named ``STEM_pairK``).
        seed: the pairs' seed (a non-negative integer).
        cell_m: metres per MovingAI cell (default 1.0); not for ROS maps.
        radius_m: the robot's radius (default: :data:`MOVINGAI_RADIUS_CELLS` cells, or
            :data:`TURTLEBOT3_RADIUS_M` on a ROS map).
        rays, range_m: the sensor's number of rays and range (default: :class:`SensorSpec`'s).

    Returns:
        The worlds and the area accounting.

    Raises:
        WorldError: a malformed map or scenario file, a bad option, a start or goal outside the map, in
            a wall, too close to one, or not connected to each other; no room for the robot or the pairs.
    """
    from scipy import ndimage  # imported on first use (start-up time)
    source = os.fspath(path)
    placement = _placement_mode(source, start, goal, scen, index, pairs)
    _check_int(source, "seed", seed, minimum=0)
    grid = read_grid_map(source, cell_m=cell_m)
    s = grid.cell_m
    radius = (MOVINGAI_RADIUS_CELLS * s if grid.kind == "MovingAI" else TURTLEBOT3_RADIUS_M) \
        if radius_m is None else _check_positive(source, "radius_m", radius_m)
    sensor = SensorSpec(rays=SensorSpec().rays if rays is None else _check_int(source, "rays", rays, minimum=1),
                        range_m=SensorSpec().range_m if range_m is None else _check_positive(source, "range_m",
                                                                                             range_m))
    labels, _ = ndimage.label(~grid.blocked)  # 4-connected free regions, 1..n (0: blocked)
    stem = Path(source).stem
    if placement == "pairs":
        piece = _largest_piece(source, grid, radius)
        kept = int(labels[piece][0])
        placements = _draw_pairs(source, grid, piece, radius, pairs, seed)
        placements = [(a, b, f"{stem}_pair{k}", f"seeded pair {k} of seed {seed}")
                      for k, (a, b) in enumerate(placements)]
    else:
        if placement == "scen":
            a, b, line = read_scen(scen, index, grid)
            where = os.fspath(scen)
            _check_cell(where, f"line {line}", "start", grid, a)
            _check_cell(where, f"line {line}", "goal", grid, b)
            placements = [(a, b, f"{stem}_scen{index}", f"start and goal of {Path(where).name} line {line} "
                                                      f"(index {index})")]
        else:
            a, b = _check_point(source, "start", start), _check_point(source, "goal", goal)
            _check_cell(source, "start", "start", grid, a)
            _check_cell(source, "goal", "goal", grid, b)
            placements = [(a, b, stem, "start and goal given")]
            where = source
        kept = _label_at(grid, labels, a)
        if _label_at(grid, labels, b) != kept:
            raise WorldError(where, "goal", f"{_fmt(b)} is not connected to the start {_fmt(a)} "
                                            "(another free region, which the import fills)")
    keep = labels == kept
    filled = ~grid.blocked & ~keep
    filled_regions = len(np.unique(labels[filled]))
    obstacles = _obstacles(grid, ~keep)
    note = (f"; {filled_regions} unreachable free region(s), {int(filled.sum())} cells, filled"
            if filled_regions else "")
    worlds = []
    for a, b, name, how in placements:
        data = {"name": name, "bounds": list(grid.bounds),
                "description": f"{grid.detail}{note}; {how}; robot radius {radius:g} m",
                "robot": {"start": list(a), "radius": radius}, "goal": {"position": list(b)},
                "sensor": {"rays": sensor.rays, "range": sensor.range_m}, "obstacles": obstacles}
        worlds.append(world_from_dict(data, source=source))
        if placement != "pairs" and radius >= 0.5 * s:
            _check_reachable(where, grid, keep, radius, a, b)
    cell_area = s * s
    return MapImport(grid=grid, worlds=tuple(worlds), blocked_area_m2=float(grid.blocked.sum()) * cell_area,
                     filled_area_m2=float(filled.sum()) * cell_area, filled_regions=filled_regions,
                     obstacle_area_m2=float(sum(o.polygon().area for o in worlds[0].obstacles)))


# --- options ----------------------------------------------------------------------------------------------


def _placement_mode(source, start, goal, scen, index, pairs) -> str:
    given = [name for name, on in (("start/goal", start is not None or goal is not None),
                                   ("scen", scen is not None), ("pairs", pairs is not None)) if on]
    if len(given) > 1:
        raise WorldError(source, given[1].split("/")[0],
                         f"give one of start/goal, scen or pairs, not {' and '.join(given)}")
    if not given:
        raise WorldError(source, "start", "give start and goal, a scen file and index, or a number of pairs")
    if given[0] == "start/goal":
        for key, value in (("start", start), ("goal", goal)):
            if value is None:
                raise WorldError(source, key, "missing (start and goal go together)")
    if given[0] == "scen":
        if index is None:
            raise WorldError(source, "index", "missing (which scenario of the scen file)")
        _check_int(os.fspath(scen), "index", index, minimum=0)
    elif index is not None:
        raise WorldError(source, "index", "only with a scen file")
    if given[0] == "pairs":
        _check_int(source, "pairs", pairs, minimum=1)
    return given[0].split("/")[0]


def _check_int(source: str, key: str, value: object, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise WorldError(source, key, f"expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_positive(source: str, key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        raise WorldError(source, key, f"must be a finite number > 0, got {value!r}")
    return float(value)


def _check_point(source: str, key: str, point: object) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in point)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise WorldError(source, key, f"expected (x, y) in metres, got {point!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise WorldError(source, key, f"must be finite, got {_fmt((x, y))}")
    return (x + 0.0, y + 0.0)


def _check_cell(source: str, key: str, what: str, grid: GridMap, point: tuple[float, float]) -> None:
    cell = grid.cell_of(point)
    if cell is None:
        raise WorldError(source, key, f"{what} {_fmt(point)} is outside the map {_fmt(grid.bounds)}")
    if grid.blocked[cell[1], cell[0]]:
        raise WorldError(source, key, f"{what} {_fmt(point)} is in a wall (blocked cell: column {cell[0]}, "
                                      f"row {cell[1]} from the top)")


def _fmt(values) -> str:
    return "(" + ", ".join(f"{v:g}" for v in values) + ")"


# --- geometry on the cell lattice -------------------------------------------------------------------------
# Lattice coordinates: x = column edge (0..W), y = row edge counted from the bottom (0..H), integers at
# the cell corners. Shapely is exact on these, so polygons are built there and scaled to metres last.


def _rectangles(mask: np.ndarray) -> np.ndarray:
    """The ``True`` cells of ``mask`` (row 0 at the top) as lattice boxes ``(K, 4)`` ``x0, y0, x1, y1``:
    runs along each row, merged with identical runs of the rows below."""
    rows = mask.shape[0]
    padded = np.zeros((rows, mask.shape[1] + 2), dtype=np.int8)
    padded[:, 1:-1] = mask
    steps = np.diff(padded, axis=1)
    out: list[tuple[int, int, int, int]] = []
    open_runs: dict[tuple[int, int], int] = {}  # (x0, x1) -> first row
    for r in range(rows + 1):
        runs = {}
        if r < rows:
            starts, ends = np.flatnonzero(steps[r] == 1), np.flatnonzero(steps[r] == -1)
            runs = {(int(a), int(b)): open_runs.pop((int(a), int(b)), r) for a, b in zip(starts, ends, strict=True)}
        out += [(a, rows - r, b, rows - r0) for (a, b), r0 in open_runs.items()]
        open_runs = runs
    return np.array(out, dtype=np.int64).reshape(-1, 4)


def _union(mask: np.ndarray) -> shapely.Geometry:
    """Union of the ``True`` cells as lattice polygons."""
    boxes = _rectangles(mask)
    if not len(boxes):
        return shapely.Polygon()
    return shapely.union_all(shapely.box(*boxes.T.astype(float)))


def _ring(coords: np.ndarray) -> np.ndarray:
    """A closed lattice ring without its closing vertex, repeated or collinear vertices, starting at its
    lowest, then leftmost vertex (integers, so the collinearity test is exact)."""
    c = np.rint(coords[:-1]).astype(np.int64)
    c = c[np.any(c != np.roll(c, 1, axis=0), axis=1)]
    prev, nxt = np.roll(c, 1, axis=0), np.roll(c, -1, axis=0)
    turn = (c[:, 0] - prev[:, 0]) * (nxt[:, 1] - c[:, 1]) - (c[:, 1] - prev[:, 1]) * (nxt[:, 0] - c[:, 0])
    c = c[turn != 0]
    first = np.lexsort((c[:, 0], c[:, 1]))[0]
    return np.roll(c, -first, axis=0)


def _obstacles(grid: GridMap, mask: np.ndarray) -> list[dict]:
    """The obstacle tables (``polygon``, ``holes``, in metres) of the cells in ``mask``, sorted by their
    first vertex (lowest, then leftmost)."""
    polys = []
    for poly in shapely.get_parts(_union(mask)):
        poly = orient(poly, 1.0)  # outer ring CCW, holes CW: the material on the left
        shell = _ring(np.asarray(poly.exterior.coords))
        holes = sorted((_ring(np.asarray(h.coords)) for h in poly.interiors), key=lambda h: (h[0, 1], h[0, 0]))
        polys.append((shell, holes))
    polys.sort(key=lambda p: (p[0][0, 1], p[0][0, 0]))
    out = []
    for shell, holes in polys:
        table: dict = {"polygon": _to_metres_ring(grid, shell)}
        if holes:
            table["holes"] = [_to_metres_ring(grid, h) for h in holes]
        out.append(table)
    return out


def _to_metres_ring(grid: GridMap, ring: np.ndarray) -> list[list[float]]:
    return np.column_stack([grid.xs(ring[:, 0]), grid.ys(ring[:, 1])]).tolist()


def _to_lattice(grid: GridMap, point) -> tuple[float, float]:
    return ((point[0] - grid.origin[0]) / grid.cell_m, (point[1] - grid.origin[1]) / grid.cell_m)


def _label_at(grid: GridMap, labels: np.ndarray, point) -> int:
    column, row = grid.cell_of(point)
    return int(labels[row, column])


def _centre_clearance(grid: GridMap) -> np.ndarray:
    """Exact distance (m) from every cell centre to the nearest blocked cell or the map's border.

    The point of a closed cell (or of the border) nearest a cell centre has coordinates that are
    multiples of half a cell, so one Euclidean distance transform over the half-cell lattice of points,
    those on or in a blocked cell or on the border being the zeros, is exact at the centres.
    """
    from scipy import ndimage  # imported on first use (start-up time)
    rows, cols = grid.blocked.shape
    wall = np.zeros((2 * rows + 1, 2 * cols + 1), dtype=bool)
    for da in range(3):
        for db in range(3):
            wall[da:da + 2 * rows:2, db:db + 2 * cols:2] |= grid.blocked
    wall[[0, -1], :] = True
    wall[:, [0, -1]] = True
    return ndimage.distance_transform_edt(~wall, sampling=0.5 * grid.cell_m)[1::2, 1::2]


def _inflated(radius_m: float) -> float:
    """The optimal-path reference's conservative inflation of a disc radius (one formula, imported late:
    ``optimal`` imports this package)."""
    from ebapf_sim.optimal import inflation_radius

    return inflation_radius(radius_m)


def _largest_piece(source: str, grid: GridMap, radius: float) -> np.ndarray:
    """Cells of the largest 4-connected set of cell centres where the robot's disc, inflated as the
    optimal-path reference inflates it, fits: a piece of the robot's configuration space in which any
    two centres are joined by axis-aligned steps that keep that clearance (the distance to a cell or
    to the border is monotone along such a step), so the reference finds a path between them."""
    from scipy import ndimage  # imported on first use (start-up time)
    fits = _centre_clearance(grid) > _inflated(radius) * (1.0 + 1e-9)
    pieces, n = ndimage.label(fits)
    if n == 0:
        raise WorldError(source, "radius_m", f"the robot (radius {radius:g} m) fits nowhere in the free space")
    sizes = np.bincount(pieces.ravel())[1:]
    return pieces == 1 + int(np.argmax(sizes))


def _draw_pairs(source: str, grid: GridMap, piece: np.ndarray, radius: float, pairs: int,
                seed: int) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Seeded start/goal cell centres in ``piece`` with clearance >= ``radius`` (see :func:`import_map`)."""
    rows, cols = np.nonzero(piece & (_centre_clearance(grid) >= 2.0 * radius - EPS_M))
    cand = np.column_stack([grid.xs(cols + 0.5), grid.ys(grid.rows - rows - 0.5)])  # cell centres (m)
    prow, pcol = np.nonzero(piece)
    extent = math.hypot(float(np.ptp(pcol)), float(np.ptp(prow))) * grid.cell_m
    separation = PAIR_SEPARATION * extent
    if len(cand) < 2:
        raise WorldError(source, "pairs", f"no room for pairs: fewer than 2 cell centres with {radius:g} m of "
                                          "clearance for the robot in the largest free region")
    out = []
    for k in range(pairs):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(k,)))
        for _ in range(_PAIR_ATTEMPTS):
            a = cand[rng.integers(len(cand))]
            far = np.flatnonzero(np.hypot(*(cand - a).T) >= separation)
            if far.size:
                b = cand[far[rng.integers(far.size)]]
                out.append(((float(a[0]), float(a[1])), (float(b[0]), float(b[1]))))
                break
        else:
            raise WorldError(source, "pairs", f"pair {k}: no two cell centres {separation:g} m apart with "
                                              "clearance for the robot in the largest free region")
    return out


def _check_reachable(source: str, grid: GridMap, keep: np.ndarray, radius: float, a, b) -> None:
    """The goal must be in the start's connected piece of configuration space: the free space shrunk by
    the radius (shapely's arcs make that piece a hair larger than the truth, never smaller). Needed only
    when the robot is at least a cell wide: a narrower one passes every passage of a free region."""
    from ebapf_sim.optimal import QUAD_SEGS

    cspace = _union(keep).buffer(-radius / grid.cell_m, quad_segs=QUAD_SEGS)
    pa, pb = shapely.points([_to_lattice(grid, a), _to_lattice(grid, b)])
    for piece in shapely.get_parts(cspace):
        if shapely.dwithin(piece, pa, 1e-9):
            if not shapely.dwithin(piece, pb, 1e-9):
                break
            return
    raise WorldError(source, "goal", f"{_fmt(b)} is not reachable from the start {_fmt(a)} by the robot "
                                     f"(radius {radius:g} m): the free space between them narrows below its diameter")
