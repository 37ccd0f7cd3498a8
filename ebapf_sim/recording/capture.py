"""The per-step capture of a recording, compiled: one call copies a step's values into the step buffer's arrays
(:class:`~ebapf_sim.recording.buffer.StepBuffer`).

A step's scalars as Python floats in a tuple, and its scan arrays kept until the batch leaves, cost 3 us a step
in the loop (measured: half of it the objects kept alive); this call about 1 us. Imported by the step buffer when
it is made, in the episode's process only (the writer process never loads numba).
"""

from __future__ import annotations

from ebapf_sim.jit import njit

__all__ = ["put_step"]


@njit
def put_step(rows, ends, hits, n, step, time_s, pos, f_att, f_rep, f_src, f_total, dist, vel, clearance, points,
              hit):
    """Row ``n`` of a batch: the step's scalars in :class:`~ebapf_sim.recording.buffer.StepBuffer`'s column order
    (step, time, x, y, the four forces' (x, y), the distance to the goal, the velocity (x, y), the clearance), and
    its beams' end points (rounded to float32) and hit mask."""
    if points.shape[0] != ends.shape[1] or hit.shape[0] != ends.shape[1]:
        raise ValueError("a scan with another number of beams than the recording's sensor")
    r = rows[n]
    r[0], r[1], r[2], r[3] = step, time_s, pos[0], pos[1]
    r[4], r[5], r[6], r[7] = f_att[0], f_att[1], f_rep[0], f_rep[1]
    r[8], r[9], r[10], r[11] = f_src[0], f_src[1], f_total[0], f_total[1]
    r[12], r[13], r[14], r[15] = dist, vel[0], vel[1], clearance
    for k in range(points.shape[0]):
        ends[n, k, 0] = points[k, 0]
        ends[n, k, 1] = points[k, 1]
        hits[n, k] = hit[k]
