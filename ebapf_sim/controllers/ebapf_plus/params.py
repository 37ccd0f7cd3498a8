"""Parameters of ``ebapf_plus`` (every one settable with ``--set NAME=VALUE``)."""

from __future__ import annotations

from dataclasses import dataclass

from ebapf_sim.controllers.sources import VANISH_RULES
from ebapf_sim.validate import require_nonnegative, require_positive


@dataclass(frozen=True, slots=True, kw_only=True)
class EbapfPlusParams:
    """EB-APF on a navigation function: the paper's attraction law, sources and tracking, nothing of its own.

    The obstacle repulsion's range and gain are not parameters: they follow from the robot and the
    other terms (see :mod:`ebapf_sim.controllers.ebapf_plus.controller`), and so do the planning
    cell and the window (see :mod:`ebapf_sim.controllers.ebapf_plus.navigation`).

    Attributes:
        ka: attractive gain (N/m): the pull is ``ka * D`` within ``d_max_m`` of the goal, ``D`` the
            navigation function (the cost of the cheapest known way to the goal, m).
        q_n: cap on the attractive force beyond ``d_max_m`` (N).
        d_max_m: navigation distance to the goal beyond which the pull is ``q_n`` (m).
        rho_min_m: clearance below which the obstacle repulsion continues linearly (m).
        v_mps: cruise speed the robot tracks along ``-grad U`` (m/s).
        f_sat_n: field magnitude at which the tracked speed reaches ``v_mps`` (N).
        kv: velocity-tracking gain (1/s): force = mass * kv * (v_desired - v).
        eq_window_s: progress window of the equilibrium detector (s).
        eq_progress_m: net displacement over the window below which the robot is stuck (m).
        max_equilibria: 0, never give up (the episode ends at the goal or at ``max_steps``).
        source_offset_m: distance from the robot at which a source is placed (m); the paper's R.
        sigma_deg: standard deviation of the source angle around point A (degrees).
        source_kr: Khatib gain of a source (N·m).
        source_rho0_m: influence range of a source, as clearance from it (m); must exceed
            ``source_offset_m`` plus the robot radius.
        source_fmax_n: cap on one source's force (N).
        vanish: when a source disappears: ``spawn`` | ``influence`` | ``literal``.
    """

    ka: float = 1.0
    q_n: float = 2.0
    d_max_m: float = 2.0
    rho_min_m: float = 0.02
    v_mps: float = 0.8
    f_sat_n: float = 1.0
    kv: float = 8.0
    eq_window_s: float = 2.0
    eq_progress_m: float = 0.15
    max_equilibria: int = 0
    source_offset_m: float = 1.0
    sigma_deg: float = 30.0
    source_kr: float = 5.0
    source_rho0_m: float = 2.5
    source_fmax_n: float = 5.0
    vanish: str = "spawn"

    def __post_init__(self) -> None:
        require_positive(self, ("ka", "q_n", "d_max_m", "rho_min_m", "v_mps", "f_sat_n", "kv", "eq_window_s",
                                "eq_progress_m", "source_offset_m", "source_kr", "source_rho0_m", "source_fmax_n"))
        require_nonnegative(self, ("sigma_deg",))
        if isinstance(self.max_equilibria, bool) or not isinstance(self.max_equilibria, int) \
                or self.max_equilibria < 0:
            raise ValueError(f"max_equilibria: must be an integer >= 0 (got {self.max_equilibria!r})")
        if self.vanish not in VANISH_RULES:
            raise ValueError(f"vanish: must be one of {', '.join(VANISH_RULES)} (got {self.vanish!r})")
