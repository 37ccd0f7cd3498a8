"""The sweep summary as a PNG (or any format matplotlib writes): success rate and median path ratio per
world and controller (the optional ``plot`` extra, matplotlib)."""

from __future__ import annotations

import importlib.util
import math
import os
from collections.abc import Sequence
from pathlib import Path

from ebapf_sim.bench.plan import BenchError
from ebapf_sim.bench.results import jsonl_path
from ebapf_sim.bench.stats import GroupSummary
from ebapf_sim.fileio import UnwritablePathError, check_writable


def plot_available() -> bool:
    """Whether the optional ``plot`` extra (matplotlib) is installed."""
    return importlib.util.find_spec("matplotlib") is not None


def plot_file(path: Path) -> Path:
    """The file a plot to ``path`` is written to: ``path``, or ``path.png`` when it has no suffix."""
    return path if path.suffix else path.with_name(path.name + ".png")


def check_plot_path(path: Path, *, out: Path | None = None) -> Path:
    """Check, without writing, that a plot can be drawn to ``path``; the file it will be written to
    (:func:`plot_file`).

    Raises:
        BenchError: without matplotlib, when ``path`` is the result file ``out`` or its JSON Lines
            file, has a suffix matplotlib cannot write, or cannot be written.
    """
    if not plot_available():
        raise BenchError("--plot needs matplotlib: pip install 'ebapf_sim[plot]'")
    target = plot_file(path)
    if out is not None and _same_file(target, out):
        raise BenchError(f"--plot {target}: the same file as --out {out}; the plot would overwrite the results "
                         "(give another --plot)")
    if out is not None and _same_file(target, jsonl_path(out)):
        raise BenchError(f"--plot {target}: the same file as {jsonl_path(out)}, the JSON Lines file of --out "
                         f"{out}; the plot would overwrite the results (give another --plot)")
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # what plot_summary draws with

    formats = sorted(FigureCanvasAgg.get_supported_filetypes())
    if target.suffix[1:].lower() not in formats:
        raise BenchError(f"--plot {target}: matplotlib cannot write {target.suffix} files (supported "
                         f"formats: {', '.join(formats)})")
    try:
        check_writable(target)
    except UnwritablePathError as exc:
        raise BenchError(f"--plot: {exc}") from None
    return target


def _same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name one file (resolved paths, or one inode: a hard link)."""
    try:
        return a.resolve() == b.resolve() or os.path.samefile(a, b)
    except (OSError, RuntimeError):  # one does not exist (samefile), a symlink loop (resolve)
        return False


def plot_summary(summaries: Sequence[GroupSummary], path: Path) -> Path:
    """Draw success rate (with its 95 % Wilson interval) and median path ratio per world and controller
    to :func:`plot_file` of ``path`` (its suffix is the format); the file written.

    Grouped bars: one group per world, one bar per controller (and parameter set). Uses
    matplotlib's object API only (no pyplot state, no display needed).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    worlds = list(dict.fromkeys(s.world for s in summaries))
    series = list(dict.fromkeys(series_label(s) for s in summaries))
    width = 0.8 / max(1, len(series))
    fig = Figure(figsize=(max(6.0, 1.6 * len(worlds) * max(1, len(series)) ** 0.5), 7.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax_ok, ax_ratio = fig.subplots(2, 1, sharex=True)
    for j, label in enumerate(series):
        xs, rate, err_lo, err_hi, ratio = [], [], [], [], []
        for i, w in enumerate(worlds):
            s = next((s for s in summaries if s.world == w and series_label(s) == label), None)
            if s is None:
                continue
            xs.append(i - 0.4 + width * (j + 0.5))
            r = s.success_rate if s.success_rate is not None else math.nan
            rate.append(r)
            err_lo.append(max(0.0, r - s.ci_low) if math.isfinite(r) else 0.0)
            err_hi.append(max(0.0, s.ci_high - r) if math.isfinite(r) else 0.0)
            ratio.append(s.median_ratio if s.median_ratio is not None else math.nan)
        ax_ok.bar(xs, rate, width, yerr=[err_lo, err_hi], capsize=3, label=label)
        ax_ratio.bar(xs, ratio, width, label=label)
    ax_ok.set_ylabel("success rate (95 % Wilson)")
    ax_ok.set_ylim(0.0, 1.05)
    ax_ok.legend(fontsize="small")
    ax_ratio.set_ylabel("median path / optimal (successes)")
    ax_ratio.axhline(1.0, color="grey", linewidth=0.8)
    ax_ratio.set_xticks(range(len(worlds)), worlds, rotation=20, ha="right")
    target = plot_file(path)
    fig.savefig(target, dpi=120, format=target.suffix[1:].lower())
    return target


def series_label(s: GroupSummary) -> str:
    """A summary's controller, with its parameter set when it has one: ``"ebapf {"source_offset_m":0.8}"``."""
    return s.controller if s.params == "{}" else f"{s.controller} {s.params}"
