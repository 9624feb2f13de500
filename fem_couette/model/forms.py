"""Weak forms of the steady azimuthal flow, u_theta = r Omega(r, z), in the axisymmetric measure r dr dz.

Momentum (theta component of div tau = 0, tau = eta gamma_dot, |gamma_dot| = r |grad Omega|):
    (1/r^2) d/dr(r^2 tau_r_theta) + d/dz tau_theta_z = 0
weak form, for every w vanishing on the Dirichlet boundaries:
    F(Omega; w) = int eta r^2 grad(Omega) . grad(w) r dr dz = 0.
The free surface (tau . n = 0) and the axis (weight r^3 -> 0) are natural. F is per radian: a residual entry
is an out-of-balance torque / (2 pi).
"""

from __future__ import annotations

from dataclasses import dataclass

from fem_couette._backend import dolfinx, ufl
from fem_couette.model.rheology import MuI, effective_viscosity


def radius(mesh):
    return ufl.SpatialCoordinate(mesh)[0]


def strain_rate_squared(omega, r):
    """|gamma_dot|^2 = r^2 |grad Omega|^2 for a purely azimuthal flow."""
    return r**2 * ufl.inner(ufl.grad(omega), ufl.grad(omega))


def hydrostatic_pressure(mesh, volume_fraction, grain_density, gravity, fill_height, surface_pressure=0.0):
    """P = phi rho_s g (H - z) + p_surface.

    The numbers enter as Constants, not literals, so that the compiled kernels do not depend on them: a sweep in
    H (or in the material) reuses one compilation instead of ~2 s of JIT per case.
    """
    z = ufl.SpatialCoordinate(mesh)[1]
    weight = dolfinx.fem.Constant(mesh, float(volume_fraction * grain_density * gravity))
    top = dolfinx.fem.Constant(mesh, float(fill_height))
    surface = dolfinx.fem.Constant(mesh, float(surface_pressure))
    return weight * (top - z) + surface


@dataclass
class Viscosity:
    """eta(|gamma_dot|^2, P) of a regularised mu(I) law, eps a dolfinx Constant (the continuation parameter)."""

    law: MuI
    kind: str
    eps: dolfinx.fem.Constant

    def __call__(self, omega, pressure):
        r = radius(omega.function_space.mesh)
        return effective_viscosity(self.law, strain_rate_squared(omega, r), pressure, self.kind, self.eps, exp=ufl.exp)


def momentum(omega, w, eta, dx):
    """Named term "momentum": int eta r^2 grad(Omega) . grad(w) r dr dz."""
    r = radius(omega.function_space.mesh)
    return eta * r**2 * ufl.inner(ufl.grad(omega), ufl.grad(w)) * r * dx


def source(f, w, dx):
    """Named term "source": - int f w r dr dz (manufactured solutions only)."""
    r = radius(w.ufl_function_space().mesh)
    return -f * w * r * dx


def boundary_torque(omega, eta, ds):
    """Torque the boundary ``ds`` exerts on the grains, per radian: int eta r^3 dOmega/dn dl.

    n is the outward normal of the grains; the traction on them is tau_theta_n = eta r dOmega/dn, its lever
    arm r, and the axisymmetric measure r. Integrating F(Omega; w) by parts shows it equals the reaction
    F(Omega; w) for w = 1 on that boundary and 0 elsewhere.
    """
    mesh = omega.function_space.mesh
    r = radius(mesh)
    n = ufl.FacetNormal(mesh)
    return eta * r**3 * ufl.dot(ufl.grad(omega), n) * ds
