"""Fits of measured quantities to the laws experiments report, with their error bars."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PowerLaw:
    """y = prefactor x^exponent, with one standard error on the exponent and the points fitted."""
    exponent: float
    exponent_error: float
    prefactor: float
    points: int

    def __call__(self, x):
        """prefactor x^exponent."""
        return self.prefactor * np.asarray(x, dtype=float) ** self.exponent


def power_law(x, y, y_error=None) -> PowerLaw:
    """Least squares of ln y = ln a + b ln x; weights 1 / (y_error / y)^2 where errors are given.

    The exponent's standard error is sqrt of the covariance's (b, b) entry: from the given errors, scaled up
    by the reduced chi^2 when the points scatter more than their error bars say (never down), or from the
    scatter alone without errors. Needs three points or more (two fix a line and leave no error)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if len(x) < 3 or np.any(x <= 0) or np.any(y <= 0):
        raise ValueError(f"a power-law fit needs three or more positive points, not {len(x)}")
    u, v = np.log(x), np.log(y)
    relative = None if y_error is None else np.asarray(y_error, dtype=float) / y
    weight = np.ones_like(u) if relative is None else 1.0 / np.maximum(relative, 1e-300) ** 2
    design = np.column_stack([np.ones_like(u), u])
    normal = design.T @ (weight[:, None] * design)
    coefficients = np.linalg.solve(normal, design.T @ (weight * v))
    chi2 = float(np.sum(weight * (v - design @ coefficients) ** 2)) / (len(u) - 2)
    covariance = np.linalg.inv(normal) * (chi2 if relative is None else max(1.0, chi2))
    return PowerLaw(float(coefficients[1]), math.sqrt(float(covariance[1, 1])), math.exp(coefficients[0]), len(u))
