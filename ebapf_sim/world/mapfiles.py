"""Readers for published grid maps: MovingAI ``.map`` and ``.scen`` files, ROS ``map_server`` YAML + image.

Each reader gives a :class:`GridMap` (which cells are blocked, their size, where the grid sits) or
raises one :class:`WorldError` whose text is one line, ``FILE: key: what is wrong`` (``key`` is a
line number, a header or YAML key, ``image``, ``file``).

Frames (metres, x right, y up). A grid of ``H`` rows and ``W`` columns of cell size ``s`` whose
lower-left corner is ``origin`` covers ``origin + [0, W s] x [0, H s]``; the cell in column ``c`` and
row ``r`` (rows counted from the top, as the files store them) covers
``origin + [c s, (c + 1) s] x [(H - 1 - r) s, (H - r) s]``. A MovingAI map has ``origin = (0, 0)``
and ``s = cell_m``; a ROS map has its ``origin`` and ``resolution``.

MovingAI ``.map`` (Sturtevant, "Benchmarks for Grid-Based Pathfinding", 2012): the lines
``type octile``, ``height H``, ``width W`` (either order), ``map``, then ``H`` rows of ``W`` characters;
``.`` ``G`` ``S`` are passable, ``@`` ``O`` ``T`` ``W`` blocked (``W``, water, counts as blocked).

ROS map YAML (``map_server``): flat ``key: value`` lines (``#`` comments), keys ``image`` (a PGM or PNG,
relative to the YAML file), ``resolution`` (m per pixel), ``origin: [x, y, yaw]`` (the lower-left
pixel's corner; yaw must be 0: the world's bounds are axis-aligned), ``negate`` (0 or 1),
``occupied_thresh``, ``free_thresh`` and optionally ``mode`` (``trinary`` or ``scale``). A pixel of
value ``p`` (Pillow scales every image to 8 bits, or 16 bits for 16-bit images, full scale ``M``;
colour pixels are the mean of their R, G, B) has occupancy ``(M - p) / M``, or ``p / M`` when
``negate`` is 1. It is free when its occupancy is below ``free_thresh``; occupied (above
``occupied_thresh``) and unknown (in between) pixels are both blocked.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ebapf_sim.limits import LIMITS, describe
from ebapf_sim.validate import did_you_mean
from ebapf_sim.world.loader import read_text
from ebapf_sim.world.spec import MAP_SUFFIXES, WorldError

__all__ = ["GridMap", "read_grid_map", "read_movingai", "read_ros_map", "read_scen"]

_FREE_CHARS = frozenset(".GS")
_BLOCKED_CHARS = frozenset("@OTW")
_ROS_REQUIRED = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
_ROS_KEYS = (*_ROS_REQUIRED, "mode")
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class GridMap:
    """A grid map: blocked cells, cell size and placement.

    Attributes:
        blocked: ``(H, W)`` read-only bool array, row 0 at the top (as stored in the files).
        cell_m: side of a cell (m).
        origin: lower-left corner of the grid ``(x, y)`` (m).
        source: the file it was read from.
        kind: ``"MovingAI"`` or ``"ROS"``.
        detail: a short human description of the file (format, size).
    """

    blocked: np.ndarray
    cell_m: float
    origin: tuple[float, float]
    source: str
    kind: str
    detail: str

    @property
    def rows(self) -> int:
        """Number of rows ``H``."""
        return int(self.blocked.shape[0])

    @property
    def cols(self) -> int:
        """Number of columns ``W``."""
        return int(self.blocked.shape[1])

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """The map's extent ``(xmin, ymin, xmax, ymax)`` (m)."""
        return (self.x(0), self.y(0), self.x(self.cols), self.y(self.rows))

    def x(self, column_edge: float) -> float:
        """x (m) of a vertical grid line counted from the left (``0 .. W``; fractions allowed)."""
        return float(self.xs(column_edge))

    def y(self, row_edge_from_bottom: float) -> float:
        """y (m) of a horizontal grid line counted from the bottom (``0 .. H``; fractions allowed)."""
        return float(self.ys(row_edge_from_bottom))

    def xs(self, column_edges: np.ndarray | float) -> np.ndarray:
        """:meth:`x` of an array of grid lines."""
        return _metres(self.origin[0], column_edges, self.cell_m)

    def ys(self, row_edges_from_bottom: np.ndarray | float) -> np.ndarray:
        """:meth:`y` of an array of grid lines."""
        return _metres(self.origin[1], row_edges_from_bottom, self.cell_m)

    def cell_centre(self, column: int, row_from_top: int) -> tuple[float, float]:
        """Centre (m) of the cell in ``column`` and ``row_from_top``."""
        return (self.x(column + 0.5), self.y(self.rows - row_from_top - 0.5))

    def cell_of(self, point: tuple[float, float]) -> tuple[int, int] | None:
        """``(column, row_from_top)`` of the cell holding ``point`` (m), or ``None`` outside the map.

        A point on a grid line belongs to the cell to its right / below it; the map's right and top
        edges belong to the last column / the first row.
        """
        u = (float(point[0]) - self.origin[0]) / self.cell_m
        v = (float(point[1]) - self.origin[1]) / self.cell_m
        if not (0.0 <= u <= self.cols and 0.0 <= v <= self.rows):
            return None
        column = min(int(math.floor(u)), self.cols - 1)
        row_from_bottom = min(int(math.floor(v)), self.rows - 1)
        return column, self.rows - 1 - row_from_bottom


def _metres(origin: float, k: np.ndarray | float, cell_m: float) -> np.ndarray:
    """``origin + k * cell_m`` rounded to the nanometre, so that ``0.05 * 7`` reads ``0.35`` in a file."""
    return np.round(origin + np.asarray(k, dtype=float) * cell_m, 9) + 0.0  # + 0.0: no negative zero


def read_grid_map(path: str | os.PathLike, *, cell_m: float | None = None) -> GridMap:
    """Read a MovingAI ``.map`` or a ROS map ``.yaml``/``.yml``, chosen by the file's suffix.

    Args:
        path: the map file.
        cell_m: metres per MovingAI cell (default 1.0); a ROS map has its own ``resolution``.

    Raises:
        WorldError: an unknown suffix, ``cell_m`` given for a ROS map, or a malformed file.
    """
    source = os.fspath(path)
    kind = MAP_SUFFIXES.get(Path(source).suffix.lower())
    if kind is None:
        raise WorldError(source, "file", f"not a map file (expected one of {', '.join(MAP_SUFFIXES)})")
    if kind == "ROS":
        if cell_m is not None:
            raise WorldError(source, "cell_m", "a ROS map has its own resolution; cell_m is for MovingAI maps")
        return read_ros_map(source)
    return read_movingai(source, cell_m=1.0 if cell_m is None else cell_m)


def read_movingai(path: str | os.PathLike, *, cell_m: float = 1.0) -> GridMap:
    """Read a MovingAI ``.map`` file (see the module docstring for the format and the frame).

    Raises:
        WorldError: unreadable file, wrong or missing header, rows that disagree with the header's
            sizes (truncated, too long, too many), an unknown character, a bad ``cell_m``.
    """
    source = os.fspath(path)
    _check_positive(source, "cell_m", cell_m)
    lines = _text(source).split("\n")
    while lines and not _strip(lines[-1]):
        lines.pop()
    header: dict[str, int] = {}
    first = _strip(lines[0]) if lines else ""
    if first.split() != ["type", "octile"]:
        raise WorldError(source, "line 1", f"expected 'type octile', got {_show(first)}")
    n = 1
    while True:
        if n >= len(lines):
            raise WorldError(source, "map", "truncated: no 'map' line after the header")
        words = _strip(lines[n]).split()
        n += 1
        if words == ["map"]:
            break
        if len(words) == 2 and words[0] in ("height", "width"):
            if words[0] in header:
                raise WorldError(source, f"line {n}", f"{words[0]!r} given twice")
            if not re.fullmatch(r"[0-9]+", words[1]) or int(words[1]) < 1:
                raise WorldError(source, words[0], f"expected a positive integer, got {_show(words[1])}")
            header[words[0]] = int(words[1])
            continue
        raise WorldError(source, f"line {n}", f"expected 'height H', 'width W' or 'map', got {_show(' '.join(words))}")
    for key in ("height", "width"):
        if key not in header:
            raise WorldError(source, key, "missing from the header")
    height, width = header["height"], header["width"]
    body = lines[n:]
    if len(body) < height:
        raise WorldError(source, "map", f"truncated: height is {height} but the file has {len(body)} rows")
    if len(body) > height:
        raise WorldError(source, f"line {n + height + 1}", f"more rows than the height {height}")
    rows = [_strip(raw) for raw in body]
    for r, row in enumerate(rows):
        if len(row) != width:
            raise WorldError(source, f"line {n + r + 1}", f"row {r} has {len(row)} characters, width is {width}")
        bad = set(row) - _FREE_CHARS - _BLOCKED_CHARS
        if bad:
            c = min(row.index(ch) for ch in bad)
            raise WorldError(source, f"line {n + r + 1}", f"unknown character {row[c]!r} in column {c} "
                                                          "(expected one of . G S @ O T W)")
    codes = np.frombuffer("".join(rows).encode("ascii"), dtype=np.uint8).reshape(height, width)
    blocked = np.isin(codes, np.frombuffer("".join(sorted(_BLOCKED_CHARS)).encode("ascii"), dtype=np.uint8))
    blocked.setflags(write=False)
    detail = f"MovingAI map {Path(source).name} ({width} x {height} cells of {cell_m:g} m)"
    return GridMap(blocked=blocked, cell_m=float(cell_m), origin=(0.0, 0.0), source=source, kind="MovingAI",
                   detail=detail)


def read_ros_map(path: str | os.PathLike) -> GridMap:
    """Read a ROS ``map_server`` YAML file and its image (see the module docstring).

    Raises:
        WorldError: unreadable file, a line that is not ``key: value``, a missing, unknown, repeated or
            malformed key, an image that is missing, not a PGM or PNG, or truncated.
    """
    source = os.fspath(path)
    keys = _yaml(source)
    for key in _ROS_REQUIRED:
        if key not in keys:
            raise WorldError(source, key, "missing required key")
    image = keys["image"][1]
    if not image:
        raise WorldError(source, "image", "empty file name")
    resolution = _yaml_number(source, keys, "resolution")
    if not resolution > 0:
        raise WorldError(source, "resolution", f"must be > 0, got {keys['resolution'][1]}")
    origin = _yaml_origin(source, keys)
    negate = keys["negate"][1]
    if negate not in ("0", "1", "true", "false"):
        raise WorldError(source, "negate", f"expected 0 or 1, got {_show(negate)}")
    occupied = _yaml_number(source, keys, "occupied_thresh")
    free = _yaml_number(source, keys, "free_thresh")
    for key, value in (("occupied_thresh", occupied), ("free_thresh", free)):
        if not 0.0 <= value <= 1.0:
            raise WorldError(source, key, f"must be in [0, 1], got {keys[key][1]}")
    if free > occupied:
        raise WorldError(source, "free_thresh", f"must be <= occupied_thresh ({occupied:g}), got {free:g}")
    mode = keys.get("mode", (0, "trinary"))[1]
    if mode not in ("trinary", "scale"):
        raise WorldError(source, "mode", f"expected 'trinary' or 'scale', got {_show(mode)}")
    image_path = Path(image) if Path(image).is_absolute() else Path(source).parent / image
    occupancy = _occupancy(source, image_path, negate=negate in ("1", "true"))
    blocked = ~(occupancy < free)  # occupied and unknown are blocked
    blocked.setflags(write=False)
    rows, cols = blocked.shape
    detail = (f"ROS map {Path(source).name} (image {Path(image).name}, {cols} x {rows} px of {resolution:g} m, "
              f"free below occupancy {free:g}, unknown counted blocked)")
    return GridMap(blocked=blocked, cell_m=resolution, origin=origin, source=source, kind="ROS", detail=detail)


def read_scen(path: str | os.PathLike, index: int, grid: GridMap
              ) -> tuple[tuple[float, float], tuple[float, float], int]:
    """Start and goal (cell centres, m) of scenario ``index`` (0-based) of a MovingAI ``.scen`` file.

    The file is ``version 1`` then one scenario a line, ``bucket map width height sx sy gx gy optimal``
    (tab- or space-separated), cells counted from the top-left. The scenario's map (its file name,
    without directories) and size must be the grid's.

    Returns:
        ``(start, goal, line_number)``.

    Raises:
        WorldError: unreadable file, no ``version`` line, ``index`` out of range, a malformed line,
            another map's scenario, a size that disagrees with the map, or a cell outside it.
    """
    source = os.fspath(path)
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise WorldError(source, "index", f"expected an integer >= 0, got {index!r}")
    lines = _text(source).split("\n")
    first = _strip(lines[0])
    if not re.fullmatch(r"version\s+1(\.0)?", first):
        raise WorldError(source, "line 1", f"expected 'version 1', got {_show(first)}")
    scenarios = [(n + 1, _strip(line)) for n, line in enumerate(lines) if n > 0 and _strip(line)]
    if index >= len(scenarios):
        raise WorldError(source, "index", f"{index} is out of range: the file has {len(scenarios)} scenarios")
    number, line = scenarios[index]
    fields = line.split("\t") if "\t" in line else line.split()
    key = f"line {number}"
    if len(fields) != 9:
        raise WorldError(source, key, f"expected 9 fields (bucket map width height sx sy gx gy optimal), "
                                      f"got {len(fields)}")
    numbers = []
    for name, text in zip(("width", "height", "sx", "sy", "gx", "gy"), fields[2:8], strict=True):
        if not re.fullmatch(r"[0-9]+", text.strip()):
            raise WorldError(source, key, f"{name}: expected a non-negative integer, got {_show(text)}")
        numbers.append(int(text))
    width, height, sx, sy, gx, gy = numbers
    named, given = Path(fields[1].strip().replace("\\", "/")).name, Path(grid.source).name
    if named.lower() != given.lower():  # many benchmark maps share a size: a size check alone lets the wrong one in
        raise WorldError(source, key, f"the scenario is for map {_show(named)}, not {given}")
    if (width, height) != (grid.cols, grid.rows):
        raise WorldError(source, key, f"map size {width} x {height} does not match {Path(grid.source).name} "
                                      f"({grid.cols} x {grid.rows})")
    for what, cx, cy in (("start", sx, sy), ("goal", gx, gy)):
        if not (cx < grid.cols and cy < grid.rows):
            raise WorldError(source, key, f"{what} cell ({cx}, {cy}) is outside the {grid.cols} x {grid.rows} map")
    return grid.cell_centre(sx, sy), grid.cell_centre(gx, gy), number


# --- helpers --------------------------------------------------------------------------------------------


def _text(source: str) -> str:
    """The file as text (ASCII/UTF-8), or a one-line error."""
    text = read_text(source)
    if not text.strip():
        raise WorldError(source, "file", "empty file")
    return text


def _strip(line: str) -> str:
    return line.rstrip(" \t\r")


def _show(text: str) -> str:
    text = text.strip()
    if not text:
        return "an empty line"
    return repr(text if len(text) <= 40 else text[:37] + "...")


def _check_positive(source: str, key: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        raise WorldError(source, key, f"must be a finite number > 0, got {value!r}")


def _yaml(source: str) -> dict[str, tuple[int, str]]:
    """Flat ``key: value`` lines -> ``{key: (line number, value text)}`` (quotes removed)."""
    keys: dict[str, tuple[int, str]] = {}
    for number, raw in enumerate(_text(source).split("\n"), start=1):
        line = _uncomment(raw).rstrip()
        if not line.strip() or line.strip() == "---":
            continue
        match = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)\s*:(?:\s+(.*))?", line)
        if match is None:
            raise WorldError(source, f"line {number}", f"expected 'key: value', got {_show(line)}")
        key, value = match.group(1), (match.group(2) or "").strip()
        if key not in _ROS_KEYS:
            raise WorldError(source, f"line {number}", f"unknown key {key!r}{did_you_mean(key, _ROS_KEYS)}")
        if key in keys:
            raise WorldError(source, f"line {number}", f"{key!r} repeats line {keys[key][0]}")
        if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
            value = value[1:-1]
        keys[key] = (number, value)
    return keys


def _uncomment(line: str) -> str:
    """``line`` without a ``#`` comment (a ``#`` inside quotes is kept)."""
    quote = ""
    for i, ch in enumerate(line):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1] in " \t"):
            return line[:i]
    return line


def _float(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) and re.fullmatch(r"[-+]?[0-9.eE+-]+", text) else None


def _yaml_number(source: str, keys: dict, key: str) -> float:
    value = _float(keys[key][1])
    if value is None:
        raise WorldError(source, key, f"expected a number, got {_show(keys[key][1])}")
    return value


def _yaml_origin(source: str, keys: dict) -> tuple[float, float]:
    text = keys["origin"][1]
    match = re.fullmatch(r"\[(.*)\]", text)
    items = [s.strip() for s in match.group(1).split(",")] if match else []
    values = [_float(s) for s in items]
    if len(values) != 3 or any(v is None for v in values):
        raise WorldError(source, "origin", f"expected [x, y, yaw] (3 numbers), got {_show(text)}")
    x, y, yaw = values
    for name, v in (("x", x), ("y", y)):
        if not LIMITS["bounds"].accepts(v):
            raise WorldError(source, "origin", f"{name} {describe('bounds')} (got {v:g})")
    if yaw != 0.0:
        raise WorldError(source, "origin", f"yaw must be 0 (a rotated map has no axis-aligned bounds), got {yaw:g}")
    return (x + 0.0, y + 0.0)


def _occupancy(source: str, image: Path, *, negate: bool) -> np.ndarray:
    """Per-pixel occupancy in [0, 1], row 0 at the top (``map_server``'s rule, see the module docstring)."""
    from PIL import Image, UnidentifiedImageError

    name = str(image)
    if image.is_dir():
        raise WorldError(source, "image", f"{name}: is a directory, not an image")
    if not image.is_file():
        raise WorldError(source, "image", f"{name}: no such file")
    try:
        with image.open("rb") as f:
            magic = f.read(8)
    except OSError as exc:
        raise WorldError(source, "image", f"{name}: cannot read ({exc.strerror or exc})") from None
    if not (magic[:2] in (b"P2", b"P5") or magic == _PNG_MAGIC):
        raise WorldError(source, "image", f"{name}: not a PGM or PNG image")
    try:
        with Image.open(image) as img:
            img.load()
            if img.mode in ("I", "I;16", "I;16B", "I;16L"):
                values, full = np.asarray(img, dtype=np.float64), 65535.0
            elif img.mode in ("L", "LA", "1"):
                values, full = np.asarray(img.convert("L"), dtype=np.float64), 255.0
            elif img.mode in ("RGB", "RGBA", "RGBX", "P", "PA"):
                values, full = np.asarray(img.convert("RGB"), dtype=np.float64).mean(axis=2), 255.0
            else:
                raise WorldError(source, "image", f"{name}: unsupported pixel format {img.mode!r}")
    except (OSError, SyntaxError, ValueError, UnidentifiedImageError, Image.DecompressionBombError) as exc:
        raise WorldError(source, "image", f"{name}: cannot read the image ({exc})") from None
    if values.ndim != 2 or values.size == 0:
        raise WorldError(source, "image", f"{name}: empty image")
    return values / full if negate else (full - values) / full
