"""PX4's position estimate against the truth over a flight: the drift figures of the demo
summary (``batmobility demo``'s "estimate vs truth" line)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class EstimateDrift:
    """PX4's position estimate against the truth over a flight, sampled together.

    Both are taken at the same instants while the vehicle flies (true altitude above 0.2 m),
    aligned at the first such sample, so jitter of either does not lengthen a path: the
    error is ``(est - est0) - (true - true0)`` in the NE plane (m).
    """

    rows: list[tuple[float, float, float, float]] = field(default_factory=list)

    def add(self, true_ne: tuple[float, float], est_ne: tuple[float, float],
            altitude_m: float) -> None:
        if altitude_m > 0.2:
            self.rows.append((*true_ne, *est_ne))

    def summary(self) -> dict[str, float]:
        """True path (m), estimated path / true path, the estimate's scale (its 1 s
        displacements fitted on the true ones), largest and final error (m), and the final
        error as a share of the true path."""
        if len(self.rows) < 2:
            return {}
        a = np.asarray(self.rows)
        true, est = a[:, :2] - a[0, :2], a[:, 2:] - a[0, 2:]
        path = float(np.linalg.norm(np.diff(true, axis=0), axis=1).sum())
        path_est = float(np.linalg.norm(np.diff(est, axis=0), axis=1).sum())
        err = np.linalg.norm(est - true, axis=1)
        # scale: least squares of the estimate's 1 s displacements on the true ones
        dt_, de_ = true[5:] - true[:-5], est[5:] - est[:-5]
        den = float((dt_ * dt_).sum())
        scale = float((dt_ * de_).sum()) / den if den > 0 else math.nan
        return {"true_path_m": path, "path_ratio": path_est / path if path > 0 else math.nan,
                "scale": scale,
                "max_error_m": float(err.max()), "final_error_m": float(err[-1]),
                "drift_pct": 100.0 * float(err[-1]) / path if path > 0 else math.nan}
