"""Annular shear without gravity, one-dimensional: an independent reference for both rheologies.

Between cylinders R_i < r < R_o under a uniform pressure P, the inner one turning at Omega_i and the outer
one at rest, the flow is Omega(r) only and the torque balance d(r^2 tau)/dr = 0 gives the stress ratio

    mu(r) = mu_i (R_i / r)^2,

mu_i unknown. The strain rate gamma_dot = -r dOmega/dr then follows from mu:
  local mu(I):   gamma_dot = I(mu) sqrt(P / rho_s) / d (closed form of Omega: tests/test_cells.py);
  non-local:     gamma_dot = g mu, with the fluidity g of the linear boundary-value problem (mu known)

    (A d)^2 (1/r) d/dr(r dg/dr) = |mu - mu_s| (g - g_loc(mu)),   dg/dr = 0 at R_i and R_o,

solved here by second-order finite volumes on ``points`` nodes (a sparse direct solve), |x| and x^+ smoothed
with the same delta as the 2D model (model.rheology.Fluidity; delta = 0 for the exact ones). Omega(r) = int_r^{R_o}
gamma_dot / r' dr', and mu_i is the root of Omega(R_i; mu_i) = Omega_i (Brent). Nothing here shares code with
the finite-element solver but the formulas of the model.

With the centripetal pressure (``density`` = phi rho_s > 0) the pressure is no longer uniform,

    P(r) = P + phi rho_s int_{R_i}^r Omega^2 r' dr'

(zero extra on the inner cylinder, as the 2D model's flat surface chooses it), the shear stress still falls as
tau(r) = mu_i P (R_i / r)^2 and mu(r) = tau(r) / P(r); P(r) is found by a fixed point (P -> Omega -> P) to a
relative change of 1e-12 (Brent solves mu_i to 1e-13).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_trapezoid
from scipy.optimize import brentq
from scipy.sparse import diags
from scipy.sparse.linalg import spsolve


@dataclass(frozen=True)
class AnnularFlow:
    """The 1D solution: the stress ratio at the inner wall, the torque on it (N m), and Omega, g on ``r``."""
    mu_inner: float
    torque: float
    r: np.ndarray
    omega: np.ndarray
    fluidity: np.ndarray


def _smoothed(x, delta):
    """(|x|, x^+) smoothed over delta as model.rheology.Fluidity does (exact for delta = 0)."""
    if delta == 0:
        return np.abs(x), np.maximum(x, 0.0)
    return np.sqrt(x * x + delta * delta), np.maximum(x, 0.0) + delta * np.log1p(np.exp(-np.abs(x) / delta))


def nonlocal_annulus(inner_radius, outer_radius, height, pressure, grain_diameter, grain_density, mu_s, b,
                     amplitude, wall_rate, smoothing=0.0, points=20001, density=0.0) -> AnnularFlow:
    """The non-local fluidity model's annular flow (the module's docstring); ``density``: phi rho_s of the
    centripetal pressure (0: the uniform pressure P alone)."""
    R_i, R_o, d = inner_radius, outer_radius, grain_diameter
    length2 = (amplitude * d) ** 2
    r = np.linspace(R_i, R_o, points)

    def fluidity(mu_i, P):
        # finite volumes on the nodes r_k: (A d)^2 [r_{k+1/2} (g_{k+1} - g_k) - r_{k-1/2} (g_k - g_{k-1})] / h^2
        # = r_k |mu - mu_s| (g_k - g_loc,k), zero flux through both walls (half cells there)
        h = r[1] - r[0]
        mu = mu_i * pressure * (R_i / r) ** 2 / P
        distance, excess = _smoothed(mu - mu_s, smoothing)
        g_loc = np.sqrt(P / grain_density) / d * excess / (b * mu)
        faces = 0.5 * (r[1:] + r[:-1])
        volume = r * h
        volume[[0, -1]] *= 0.5
        diagonal = volume * distance
        diagonal[:-1] += length2 * faces / h
        diagonal[1:] += length2 * faces / h
        matrix = diags([-length2 * faces / h, diagonal, -length2 * faces / h], [-1, 0, 1], format="csc")
        return spsolve(matrix, volume * distance * g_loc), mu

    def omega(mu_i, P):
        g, mu = fluidity(mu_i, P)
        rate = g * mu
        # Omega(r) = int_r^R_o gamma_dot / r' dr'
        outward = cumulative_trapezoid(rate / r, r, initial=0.0)
        return outward[-1] - outward, g

    def flow(P):
        mu_i = brentq(lambda mu: omega(mu, P)[0][0] - wall_rate, mu_s * (1 + 1e-9), mu_s * 2, xtol=1e-14,
                      rtol=1e-13)
        return (mu_i, *omega(mu_i, P))

    P = np.full_like(r, pressure)
    mu_i, values, g = flow(P)
    change = 0.0
    for _ in range(100 if density > 0 else 0):
        updated = pressure + density * cumulative_trapezoid(values**2 * r, r, initial=0.0)
        change, P = np.max(np.abs(updated - P)) / pressure, updated
        mu_i, values, g = flow(P)
        if change < 1e-12:
            break
    if change >= 1e-12:
        raise RuntimeError(f"the centripetal pressure's fixed point did not converge (last change {change:.1e})")
    return AnnularFlow(mu_i, 2 * math.pi * R_i**2 * mu_i * pressure * height, r, values, g)
