"""Statistics for benchmark rows: the Wilson score interval and per-group summaries.

A *row* is the documented episode result (:data:`ebapf_sim.episode.RESULT_FIELDS`) plus ``params``
(the compact JSON of the overrides) and ``error`` (``None``, or ``"ExcType: message"`` when the
episode crashed). Error rows are counted but never enter a rate, a median or a mean.

Conventions, chosen so that a failed run cannot make a controller look efficient:

* path length, its ratio to the optimum and the step count are medians over the episodes that
  **reached the goal** (a robot that stalls after 2 m has a short path, not a good one);
* the contact share (episodes with at least one contact), the mean contacts, equilibria and
  sources and the median wall time are over **every** finished (non-error) episode.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

Z95 = 1.959963984540054
"""The two-sided 95 % standard-normal quantile (``scipy.stats.norm.ppf(0.975)``)."""


def wilson_interval(successes: int, n: int, *, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion.

    ``(p + z²/2n ± z·sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n)`` with ``p = successes / n``; the same
    formula as ``statsmodels.stats.proportion.proportion_confint(method="wilson")``. Unlike the
    normal (Wald) interval it stays inside [0, 1] and is not degenerate at 0/n or n/n.

    Args:
        successes: number of successes, ``0 <= successes <= n``.
        n: number of trials; ``n == 0`` gives the uninformative ``(0.0, 1.0)``.
        z: standard-normal quantile of the confidence level (default 95 %).

    Returns:
        ``(low, high)``, clipped to [0, 1].

    Raises:
        ValueError: on a negative ``n`` or ``successes`` outside ``[0, n]``.
    """
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4 * n * n)) / denom
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def median_or_none(values: Iterable[float | int | None]) -> float | None:
    """Median of the finite values, ignoring ``None``/NaN; ``None`` when nothing is left."""
    clean = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return statistics.median(clean) if clean else None


def mean_or_none(values: Iterable[float | int | None]) -> float | None:
    """Mean of the finite values, ignoring ``None``/NaN; ``None`` when nothing is left."""
    clean = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return statistics.fmean(clean) if clean else None


def path_ratio(row: Mapping[str, Any]) -> float | None:
    """``path_length_m / optimal_length_m`` of a row, or ``None`` without a usable optimum."""
    opt, length = row.get("optimal_length_m"), row.get("path_length_m")
    if opt is None or length is None or not opt > 0:
        return None
    return float(length) / float(opt)


@dataclass(frozen=True, slots=True)
class GroupSummary:
    """The statistics of one group of rows (one world × controller × parameter set).

    Attributes:
        world: world name.
        controller: controller name.
        params: compact JSON of the group's overrides (``"{}"`` for the defaults).
        episodes: finished (non-error) episodes.
        errors: crashed episodes (error rows).
        successes: episodes that reached the goal.
        success_rate: ``successes / episodes`` (``None`` without episodes).
        ci_low: lower end of the 95 % Wilson interval of the success rate.
        ci_high: upper end of the 95 % Wilson interval.
        median_path_m: median path length of the successful episodes (m).
        median_ratio: median of path length / optimal length over the successful episodes.
        median_steps: median step count of the successful episodes.
        contact_share: share of finished episodes with at least one contact.
        mean_contacts: mean contact count per finished episode.
        mean_equilibria: mean detected equilibria per finished episode.
        mean_sources: mean injected virtual sources per finished episode.
        median_wall_s: median wall time per finished episode (s).
    """

    world: str
    controller: str
    params: str
    episodes: int
    errors: int
    successes: int
    success_rate: float | None
    ci_low: float
    ci_high: float
    median_path_m: float | None
    median_ratio: float | None
    median_steps: float | None
    contact_share: float | None
    mean_contacts: float | None
    mean_equilibria: float | None
    mean_sources: float | None
    median_wall_s: float | None

    def as_dict(self) -> dict[str, Any]:
        """The summary as a plain dict (JSON-ready)."""
        return asdict(self)


def summarize_group(world: str, controller: str, params: str, rows: Sequence[Mapping[str, Any]]) -> GroupSummary:
    """Summarise the rows of one group (see the module docstring for what each statistic covers).

    Args:
        world: the group's world name.
        controller: the group's controller name.
        params: the group's overrides as compact JSON.
        rows: the group's rows, error rows included.

    Returns:
        The group's :class:`GroupSummary`.
    """
    done = [r for r in rows if not r.get("error")]
    wins = [r for r in done if r.get("reached_goal")]
    n, k = len(done), len(wins)
    low, high = wilson_interval(k, n)
    contacts = [int(r["collisions"]) for r in done if r.get("collisions") is not None]
    return GroupSummary(
        world=world, controller=controller, params=params, episodes=n, errors=len(rows) - n, successes=k,
        success_rate=k / n if n else None, ci_low=low, ci_high=high,
        median_path_m=median_or_none(r.get("path_length_m") for r in wins),
        median_ratio=median_or_none(path_ratio(r) for r in wins),
        median_steps=median_or_none(r.get("steps") for r in wins),
        contact_share=sum(c > 0 for c in contacts) / len(contacts) if contacts else None,
        mean_contacts=mean_or_none(contacts),
        mean_equilibria=mean_or_none(r.get("equilibria") for r in done),
        mean_sources=mean_or_none(r.get("sources_injected") for r in done),
        median_wall_s=median_or_none(r.get("wall_time_s") for r in done))


def episode_rows(rows: Iterable[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The rows with a fleet's per-robot rows (same world, controller, seed and params, robots 0, 1, ...)
    merged into one episode row: reached the goal if every robot did; contacts, equilibria, sources and
    path length summed; steps the episode's (the last robot's); the smallest clearance; no optimal length.

    Rows of the same key and the same robot are different episodes (two files holding the same episode,
    or worlds a caller renamed to one name): each gets an episode of its own, never a fleet's merge."""
    merged: dict[tuple, list[list[Mapping[str, Any]]]] = {}  # key -> its episodes, each a list of robots' rows
    for r in rows:
        episodes = merged.setdefault((r.get("world"), r.get("controller"), r.get("seed"), r.get("params")), [])
        robot = int(r.get("robot") or 0)
        home = next((e for e in episodes if all(int(x.get("robot") or 0) != robot for x in e)), None)
        if home is None:
            episodes.append(home := [])
        home.append(r)
    out: list[Mapping[str, Any]] = []
    for group in (e for episodes in merged.values() for e in episodes):
        if len(group) == 1:
            out.append(group[0])
            continue
        first = dict(group[0])
        if any(r.get("error") for r in group):
            first["error"] = next(r["error"] for r in group if r.get("error"))
            out.append(first)
            continue

        def total(key: str, rs: list[Mapping[str, Any]] = group) -> Any:
            vals = [r.get(key) for r in rs]
            return None if any(v is None for v in vals) else sum(vals)

        first.update(robot=None, reached_goal=all(r.get("reached_goal") for r in group),
                     steps=max(int(r.get("steps") or 0) for r in group), optimal_length_m=None,
                     path_length_m=total("path_length_m"), collisions=total("collisions"),
                     equilibria=total("equilibria"), sources_injected=total("sources_injected"),
                     min_clearance_m=min((r["min_clearance_m"] for r in group if r.get("min_clearance_m") is not None),
                                         default=None))
        for key in ("contacts_static", "contacts_mover", "contacts_robot"):
            first[key] = total(key)
        out.append(first)
    return out


def summarize(rows: Iterable[Mapping[str, Any]]) -> list[GroupSummary]:
    """One :class:`GroupSummary` per (world, controller, params), in order of first appearance.

    A fleet's episode counts once (:func:`episode_rows`): it succeeds when every robot reached its goal.

    Args:
        rows: result rows (each with ``world``, ``controller`` and ``params``).

    Returns:
        The summaries, one per group.
    """
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for r in episode_rows(rows):
        groups.setdefault((str(r["world"]), str(r["controller"]), str(r.get("params") or "{}")), []).append(r)
    return [summarize_group(w, c, p, rs) for (w, c, p), rs in groups.items()]
