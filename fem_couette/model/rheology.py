"""Local mu(I) rheology (GDR MiDi 2004; Jop, Forterre & Pouliquen 2006) and its regularisations, and the
non-local granular fluidity (Kamrin & Koval 2012; Henann & Kamrin 2013).

Every function is written with arithmetic only, so it takes UFL expressions and NumPy arrays alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class MuI:
    """mu(I) = mu_s + (mu_2 - mu_s) / (I_0 / I + 1), with I = |gamma_dot| d / sqrt(P / rho_s)."""

    mu_s: float
    mu_2: float
    I_0: float
    grain_diameter: float
    grain_density: float

    @classmethod
    def from_material(cls, material) -> MuI:
        """The law of a scene's [material]."""
        return cls(material.mu_s, material.mu_2, material.I_0, material.grain_diameter, material.grain_density)

    def inertial_number(self, strain_rate, pressure):
        """I = |gamma_dot| d / sqrt(P / rho_s)."""
        return strain_rate * self.grain_diameter / (pressure / self.grain_density) ** 0.5

    def friction(self, strain_rate, pressure):
        """mu(I) written as mu_s + (mu_2 - mu_s) |gamma_dot| d / (I_0 sqrt(P/rho_s) + |gamma_dot| d).

        The same law as mu_s + (mu_2 - mu_s) I / (I_0 + I), but finite where P = 0 (the free surface) or
        |gamma_dot| = 0.
        """
        gd = strain_rate * self.grain_diameter
        return self.mu_s + (self.mu_2 - self.mu_s) * gd / (self.I_0 * (pressure / self.grain_density) ** 0.5 + gd)


def effective_viscosity(law: MuI, strain_rate_squared, pressure, kind: str, eps, exp=None):
    """eta with |tau| = eta |gamma_dot|, regularised so that it is finite where |gamma_dot| -> 0.

    kind "sqrt":          eta = mu(I(g)) P / g with g = sqrt(|gamma_dot|^2 + eps^2)
    kind "papanastasiou": eta = mu_s P (1 - exp(-g/eps)) / g + (mu(I(g)) - mu_s) P / g,
                          g = sqrt(|gamma_dot|^2 + (1e-3 eps)^2) (the small floor only keeps the Jacobian
                          finite at gamma_dot = 0; the rate part (mu - mu_s) P / g is regular by itself).
    ``exp`` is the exponential of the caller's algebra (ufl.exp or numpy.exp), needed for papanastasiou.
    """
    if kind == "sqrt":
        rate = (strain_rate_squared + eps**2) ** 0.5
        return law.friction(rate, pressure) * pressure / rate
    if kind == "papanastasiou":
        rate = (strain_rate_squared + (1e-3 * eps) ** 2) ** 0.5
        yield_part = law.mu_s * pressure * (1 - exp(-rate / eps)) / rate
        gd = rate * law.grain_diameter
        rate_part = (law.mu_2 - law.mu_s) * law.grain_diameter * pressure / (
            law.I_0 * (pressure / law.grain_density) ** 0.5 + gd)
        return yield_part + rate_part
    raise ValueError(f"unknown regularisation {kind!r}")


@dataclass(frozen=True)
class Fluidity:
    """The non-local granular fluidity model (Kamrin & Koval, PRL 108, 178301, 2012; Henann & Kamrin, PNAS 110,
    6730, 2013), steady: flow rule |gamma_dot| = g mu, mu = |tau| / P (an effective viscosity eta = P / g), and

        xi(mu)^2 lap(g) = g - g_loc(mu, P),   xi = A d / sqrt(|mu - mu_s|),
        g_loc = sqrt(P / rho_s) / d (mu - mu_s)^+ / (b mu)

    (g_loc is the local law mu = mu_s + b I written as a fluidity). Multiplied by |mu - mu_s| the equation is
    finite at mu = mu_s: (A d)^2 lap(g) = |mu - mu_s| (g - g_loc). |x| and x^+ are only continuous at 0 (Newton
    then crawls where mu crosses mu_s); both are smoothed over ``smoothing`` (delta): |x| ~ sqrt(x^2 + delta^2)
    and x^+ ~ delta ln(1 + exp(x / delta)) (softplus: exponentially small below mu_s, where the algebraic
    (x + |x|) / 2 would give the plugs a fluidity ~ delta^2 / |mu - mu_s| of their own, larger than the
    cooperative one a few xi from the band). analysis.annular measures what delta changes.
    """

    mu_s: float
    b: float
    amplitude: float
    grain_diameter: float
    grain_density: float
    smoothing: float

    @classmethod
    def from_scene(cls, scene) -> Fluidity:
        """The model of a scene's [material] (b = (mu_2 - mu_s) / I_0 where material.b = 0) and its smoothing
        delta = physics.fluidity_smoothing x b I_drive, I_drive = Omega_0 d / sqrt(P_bottom / rho_s).

        Why relative: in a slow flow mu - mu_s ~ b I is tiny where grains flow (1.5e-5 at 0.0016 rad/s in Jop's
        cell), so a fixed delta would smooth away the very excess that drives the flow, the more so the slower
        the drive, and fake a rate dependence. Measured (paper/NONLOCAL.md, section 1): the band converges
        once delta is below about 2 b I_drive."""
        m = scene.material
        b = local_slope(m)
        return cls(m.mu_s, b, m.nonlocal_amplitude, m.grain_diameter, m.grain_density,
                   scene.physics.fluidity_smoothing * b * drive_inertial_number(scene))

    def distance(self, mu):
        """|mu - mu_s|, smoothed: sqrt((mu - mu_s)^2 + delta^2)."""
        return ((mu - self.mu_s) ** 2 + self.smoothing**2) ** 0.5

    def excess(self, mu, log, exp, absolute, maximum):
        """(mu - mu_s)^+ smoothed: delta ln(1 + exp(x / delta)), written max(x, 0) + delta ln(1 + exp(-|x| /
        delta)) so that it never overflows; ``log``, ``exp``, ``absolute``, ``maximum``: the caller's algebra
        (UFL's or NumPy's)."""
        x, delta = mu - self.mu_s, self.smoothing
        return maximum(x, 0.0) + delta * log(1 + exp(-absolute(x) / delta))

    def local_fluidity(self, mu, pressure, excess):
        """g_loc = sqrt(P / rho_s) / d (mu - mu_s)^+ / (b mu), with ``excess`` the value of (mu - mu_s)^+."""
        return (pressure / self.grain_density) ** 0.5 / self.grain_diameter * excess / (self.b * mu)

    def length_squared(self):
        """(A d)^2: xi^2 |mu - mu_s|."""
        return (self.amplitude * self.grain_diameter) ** 2


def bottom_pressure(scene) -> float:
    """P_bottom = phi rho_s g H + p_surface (Pa)."""
    m = scene.material
    return m.volume_fraction * m.grain_density * scene.drive.gravity * scene.geometry.fill_height \
        + scene.physics.surface_pressure


def drive_inertial_number(scene) -> float:
    """I_drive = Omega_0 d / sqrt(P_bottom / rho_s): the inertial number of a shear rate Omega_0 (the fastest
    wall's) under the bottom's pressure P_bottom = phi rho_s g H + p_surface."""
    m, d = scene.material, scene.drive
    pressure = bottom_pressure(scene)
    # model.scene.drive_scale, without importing the module that imports this one: a wall that is absent
    # (no inner cylinder, a frictionless bottom) is refused a velocity by the scene's relations
    rate = max(abs(d.disc_angular_velocity), abs(d.ring_angular_velocity), abs(d.wall_angular_velocity),
               abs(d.inner_wall_angular_velocity))
    return rate * m.grain_diameter / math.sqrt(pressure / m.grain_density)


def local_slope(material) -> float:
    """b of the non-local model's local law mu = mu_s + b I: material.b, or (mu_2 - mu_s) / I_0 where it is 0
    (the small-I slope of mu(I), so that both models share their slow-flow law)."""
    return material.b if material.b > 0 else (material.mu_2 - material.mu_s) / material.I_0

