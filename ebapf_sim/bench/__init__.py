"""Benchmark sweeps: every (world, controller, seed, parameter set) once, serially, in local worker
processes or as Ray tasks, streamed to a CSV file and a JSON Lines file as the episodes finish.

The modules, in the order a sweep uses them (``ebapf bench`` and ``ebapf compare`` are thin shells
around them):

1. :mod:`~ebapf_sim.bench.plan`: :func:`suite_files` picks the world files of a suite;
   :func:`param_sets` expands ``--set`` and ``--grid`` into parameter sets; :func:`plan_tasks`
   validates everything and builds the :class:`Task` list (one task is one whole episode).
2. :mod:`~ebapf_sim.bench.backends`: :func:`run_task` is the one task function every backend runs;
   :func:`open_sweep` runs tasks on a backend and yields rows as they finish; :func:`run_serial`
   runs them in this process (with recorders).
3. :mod:`~ebapf_sim.bench.results`: :class:`ResultWriter` appends each row to both files (flushed
   and fsynced, one whole line at a time); :func:`read_rows` and :func:`finished_rows` read a
   previous sweep back; :func:`run_sweep` runs a plan into the files, resuming if asked.
4. :mod:`~ebapf_sim.bench.stats`: Wilson intervals and per-group summaries;
   :mod:`~ebapf_sim.bench.plot`: the summary as a PNG.

Rows: the documented episode result (:data:`~ebapf_sim.episode.RESULT_FIELDS`) plus ``params``, the
compact JSON of the overrides applied to that controller (keys sorted, values typed, ``{}`` for the
defaults), and ``error``: ``None``, or ``"ExcType: message"`` when the episode raised, in which case
the result fields are empty. A row is identified by (world, controller, seed, params).
"""

from ebapf_sim.bench.backends import (
    BACKENDS,
    THREAD_ENV,
    check_backend,
    error_row,
    open_sweep,
    ray_available,
    run_serial,
    run_task,
)
from ebapf_sim.bench.plan import (
    ROW_FIELDS,
    SUITES,
    BenchError,
    Task,
    canonical_overrides,
    check_keys,
    controller_keys,
    param_sets,
    params_json,
    plan_tasks,
    suite_files,
    with_optimal,
)
from ebapf_sim.bench.plot import check_plot_path, plot_available, plot_summary
from ebapf_sim.bench.results import (
    ResultWriter,
    Skipped,
    check_csv_header,
    check_out_path,
    check_sweep,
    comparable,
    finished_rows,
    jsonable_row,
    jsonl_path,
    read_rows,
    resume,
    rewrite_results,
    row_key,
    run_sweep,
    write_atomic,
)
from ebapf_sim.bench.stats import GroupSummary, summarize, summarize_group, wilson_interval

__all__ = [
    "BACKENDS", "ROW_FIELDS", "SUITES", "THREAD_ENV", "BenchError", "GroupSummary", "ResultWriter", "Skipped",
    "Task", "canonical_overrides", "check_backend", "check_csv_header", "check_keys", "check_out_path",
    "check_plot_path", "check_sweep",
    "comparable", "controller_keys", "error_row", "finished_rows", "jsonable_row", "jsonl_path", "open_sweep",
    "param_sets", "params_json", "plan_tasks", "plot_available", "plot_summary", "ray_available", "read_rows",
    "resume", "rewrite_results", "row_key", "run_serial", "run_sweep", "run_task", "suite_files", "summarize",
    "summarize_group", "wilson_interval", "with_optimal", "write_atomic",
]
