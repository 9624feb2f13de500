"""Local mu(I) rheology (GDR MiDi 2004; Jop, Forterre & Pouliquen 2006) and its regularisations.

Every function is written with arithmetic only, so it takes UFL expressions and NumPy arrays alike.
"""

from __future__ import annotations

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
