"""Seeded grid maps in the MovingAI ``.map`` format, of the kinds the published benchmarks hold.

They are held-out test material for controllers developed on the published sample maps: rooms
(square rooms, one-cell doors), mazes (corridors of a given width), random blocked cells,
warehouses (shelf blocks and aisles), city streets (blocks of random size between streets of random
width) and caves (cellular automaton, as in game maps). Each is ``(H, W)`` booleans (``True`` =
blocked), row 0 at the top as in the format; :func:`to_movingai` writes the text. The same kind,
size and seed always give the same map.
"""

from __future__ import annotations

import numpy as np

KINDS = ("room", "maze", "random", "warehouse", "streets", "cave")


def generate(kind: str, seed: int, size: int = 64) -> np.ndarray:
    """A ``size`` x ``size`` map of ``kind`` (blocked = True), its free space in one connected piece."""
    if kind not in KINDS:
        raise ValueError(f"kind: must be one of {', '.join(KINDS)} (got {kind!r})")
    rng = np.random.default_rng(np.random.SeedSequence([seed, KINDS.index(kind)]))
    blocked = {"room": _rooms, "maze": _maze, "random": _random, "warehouse": _warehouse, "streets": _streets,
               "cave": _cave}[kind](rng, size)
    return _keep_largest_free(blocked)


def to_movingai(blocked: np.ndarray) -> str:
    """The map as MovingAI ``.map`` text (``@`` blocked, ``.`` free)."""
    h, w = blocked.shape
    rows = ["".join("@" if b else "." for b in row) for row in blocked]
    return f"type octile\nheight {h}\nwidth {w}\nmap\n" + "\n".join(rows) + "\n"


def _keep_largest_free(blocked: np.ndarray) -> np.ndarray:
    from scipy import ndimage  # imported on first use (start-up time)
    labels, n = ndimage.label(~blocked)  # 4-connected free regions
    if n <= 1:
        return blocked
    sizes = ndimage.sum_labels(np.ones_like(labels), labels, index=np.arange(1, n + 1))
    return labels != 1 + int(np.argmax(sizes))


def _rooms(rng: np.random.Generator, size: int) -> np.ndarray:
    """Square rooms of 7 free cells between one-cell walls; doors along a random spanning tree plus extras."""
    room = 8
    m = np.zeros((size, size), dtype=bool)
    m[::room, :] = True
    m[:, ::room] = True
    k = size // room
    edges = [((r, c), (r, c + 1)) for r in range(k) for c in range(k - 1)]
    edges += [((r, c), (r + 1, c)) for r in range(k - 1) for c in range(k)]
    order = rng.permutation(len(edges))
    parent = {(r, c): (r, c) for r in range(k) for c in range(k)}

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for i in order:
        a, b = edges[i]
        joined = find(a) != find(b)
        if joined:
            parent[find(a)] = find(b)
        if joined or rng.random() < 0.35:
            off = 1 + int(rng.integers(0, room - 1))
            if a[0] == b[0]:  # left-right neighbours: a door in the vertical wall between them
                m[a[0] * room + off, b[1] * room] = False
            else:
                m[b[0] * room, a[1] * room + off] = False
    return m


def _maze(rng: np.random.Generator, size: int, corridor: int = 4) -> np.ndarray:
    """A perfect maze (randomised depth-first search) of ``corridor``-cell passages and one-cell walls."""
    pitch = corridor + 1
    k = (size - 1) // pitch
    m = np.ones((size, size), dtype=bool)
    seen = np.zeros((k, k), dtype=bool)

    def carve(r, c):
        m[1 + r * pitch: 1 + r * pitch + corridor, 1 + c * pitch: 1 + c * pitch + corridor] = False

    stack = [(int(rng.integers(k)), int(rng.integers(k)))]
    seen[stack[0]] = True
    carve(*stack[0])
    while stack:
        r, c = stack[-1]
        nbrs = [(r + dr, c + dc) for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0))
                if 0 <= r + dr < k and 0 <= c + dc < k and not seen[r + dr, c + dc]]
        if not nbrs:
            stack.pop()
            continue
        nr, nc = nbrs[int(rng.integers(len(nbrs)))]
        seen[nr, nc] = True
        carve(nr, nc)
        r0, r1 = 1 + min(r, nr) * pitch, 1 + max(r, nr) * pitch + corridor
        c0, c1 = 1 + min(c, nc) * pitch, 1 + max(c, nc) * pitch + corridor
        m[r0:r1, c0:c1] = False  # the wall between the two cells is opened over the corridor's width
        stack.append((nr, nc))
    return m


def _random(rng: np.random.Generator, size: int, fraction: float = 0.10) -> np.ndarray:
    """Each cell blocked with probability ``fraction``."""
    return rng.random((size, size)) < fraction


def _warehouse(rng: np.random.Generator, size: int) -> np.ndarray:
    """Shelf blocks two cells deep and 6–10 long, separated by aisles two cells wide, with an open margin."""
    m = np.zeros((size, size), dtype=bool)
    margin = 6
    r = margin
    length = int(rng.integers(6, 11))
    while r + 2 <= size - margin:
        c = margin + int(rng.integers(0, 3))
        while c + length <= size - margin:
            m[r:r + 2, c:c + length] = True
            c += length + 2
        r += 4
    return m


def _streets(rng: np.random.Generator, size: int) -> np.ndarray:
    """City blocks of 6–16 cells between streets 2–4 cells wide; some blocks are left open (squares)."""
    m = np.zeros((size, size), dtype=bool)

    def cuts():
        out, x = [], int(rng.integers(2, 5))
        while x < size:
            block = int(rng.integers(6, 17))
            out.append((x, min(x + block, size)))
            x += block + int(rng.integers(2, 5))
        return out

    for r0, r1 in cuts():
        for c0, c1 in cuts():
            if rng.random() < 0.85:
                m[r0:r1, c0:c1] = True
    return m


def _cave(rng: np.random.Generator, size: int) -> np.ndarray:
    """Cellular-automaton caves (45 % fill, five smoothing passes of the 4-5 rule)."""
    from scipy import ndimage  # imported on first use (start-up time)
    m = rng.random((size, size)) < 0.45
    kernel = np.ones((3, 3), dtype=int)
    for _ in range(5):
        n = ndimage.convolve(m.astype(int), kernel, mode="constant", cval=1)
        m = n >= 5
    return m
