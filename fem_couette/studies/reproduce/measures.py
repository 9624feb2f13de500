"""Numbers read off a sweep's rows: where omega_p crosses a level, the transition's start, centre, end and
width, the steepest interval, the hysteresis between two sweeps, a power-law fit and a mesh difference."""

from __future__ import annotations

import math

import numpy as np

from fem_couette.analysis.qoi import CLOSED_ABOVE, OPEN_BELOW


def crossing(h: np.ndarray, y: np.ndarray, level: float) -> float | None:
    """First H where y rises through ``level`` (linear interpolation between samples)."""
    for k in range(len(h) - 1):
        if y[k] < level <= y[k + 1]:
            return float(h[k] + (level - y[k]) * (h[k + 1] - h[k]) / (y[k + 1] - y[k]))
    return None


def transition(rows: list[dict]) -> dict:
    """Start (omega_p = 0.03), centre (0.5), end (0.97) and width of the open-closed transition in H/R_s."""
    rows = sorted((r for r in rows if r["converged"]), key=lambda r: r["height_ratio"])
    h = np.array([r["height_ratio"] for r in rows])
    wp = np.array([r["precession"] for r in rows])
    out = {"start": crossing(h, wp, OPEN_BELOW), "centre": crossing(h, wp, 0.5), "end": crossing(h, wp, CLOSED_ABOVE)}
    out["width"] = out["end"] - out["start"] if out["start"] is not None and out["end"] is not None else None
    steps = np.diff(wp)
    out["largest_decrease"] = float(max(0.0, -steps.min())) if len(steps) else 0.0
    out["largest_step"] = float(steps.max()) if len(steps) else 0.0
    return out


def steepest(rows: list[dict]) -> tuple[float, float]:
    """The interval of H/R_s over which omega_p rises most between neighbouring samples."""
    rows = sorted((r for r in rows if r["converged"]), key=lambda r: r["height_ratio"])
    k = int(np.argmax(np.diff([r["precession"] for r in rows])))
    return rows[k]["height_ratio"], rows[k + 1]["height_ratio"]


def hysteresis(increasing: list[dict], decreasing: list[dict]) -> float:
    """max |omega_p(up) - omega_p(down)| over the heights both sweeps solved."""
    down = {round(r["height_ratio"], 6): r["precession"] for r in decreasing if r["converged"]}
    diffs = [abs(r["precession"] - down[round(r["height_ratio"], 6)]) for r in increasing
             if r["converged"] and round(r["height_ratio"], 6) in down]
    return float(max(diffs)) if diffs else math.nan


def power_law(x, y) -> dict:
    """Least squares of log y = log A + alpha log x; alpha's standard error from the fit's covariance."""
    x, y = np.log(np.asarray(x, dtype=float)), np.log(np.asarray(y, dtype=float))
    if len(x) > 2:
        (alpha, log_a), cov = np.polyfit(x, y, 1, cov=True)
        error = float(math.sqrt(cov[0, 0]))
    else:
        alpha, log_a = np.polyfit(x, y, 1)
        error = math.nan
    return {"exponent": float(alpha), "prefactor": float(math.exp(log_a)), "fit_error": error}


def difference(fine, coarse):
    """|fine - coarse|, or None where either is missing."""
    return abs(fine - coarse) if fine is not None and coarse is not None else None
