"""Motion-based equilibrium (local-minimum) detection."""

from __future__ import annotations

import math
from collections import deque

import numpy as np


class EquilibriumDetector:
    """Fires when the robot, not at its goal, has made no progress over a window.

    Progress is the net displacement between now and ``window_steps`` steps ago; the detector
    fires when it is below ``progress_m``, then forgets its history, so a robot that stays stuck
    is detected again one window later (every detection is counted).
    """

    def __init__(self, *, window_steps: int, progress_m: float):
        if window_steps < 1:
            raise ValueError("window_steps must be >= 1")
        self.window_steps = int(window_steps)
        self.progress_m = float(progress_m)
        self._hist: deque[tuple[float, float]] = deque(maxlen=self.window_steps + 1)

    def update(self, position: np.ndarray | tuple[float, float], *, at_goal: bool) -> bool:
        """Add the current position; return whether an equilibrium is detected now."""
        x, y = float(position[0]), float(position[1])
        if at_goal:
            self._hist.clear()
            return False
        self._hist.append((x, y))
        if len(self._hist) <= self.window_steps:
            return False
        x0, y0 = self._hist[0]
        if math.hypot(x - x0, y - y0) < self.progress_m:
            self._hist.clear()
            return True
        return False
