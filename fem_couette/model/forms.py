"""The weak form of the azimuthal flow u_theta = r Omega(r, z), as named terms, in the axisymmetric measure
r dr dz.

Momentum (theta component of phi rho_s du_theta/dt = div tau, tau = eta gamma_dot, |gamma_dot| = r |grad Omega|):
    phi rho_s r dOmega/dt = (1/r^2) d/dr(r^2 tau_r_theta) + d/dz tau_theta_z
weak form, for every w vanishing on the Dirichlet boundaries, the sum of the terms a problem uses:

    "momentum"  int eta r^2 grad(Omega) . grad(w) r dr dz
    "inertia"   int phi rho_s r^2 dOmega/dt w r dr dz          (the spin-up; dOmega/dt from the time stepper)
    "source"    - int f w r dr dz                               (manufactured solutions)

The non-local fluidity model (model.rheology.Fluidity) solves for (Omega, g) together, with test functions
(w, q): "momentum" with eta = P / g+ (``fluidity_viscosity``), and

    "fluidity"  c int [ (A d)^2 grad(g) . grad(q) + |mu - mu_s| (g - g_loc(mu, P)) q ] r dr dz

(zero flux of g on every boundary: natural), mu = |gamma_dot| / g+ (``fluidity_friction``), c = P_ref / g_ref
a weight (Pa s) that makes its entries torques, like those of "momentum".

F(Omega; w) = sum of the terms = 0 (``weak_form``). The free surface (tau . n = 0) and the axis (weight
r^3 -> 0) are natural. F is per radian: a residual entry is an out-of-balance torque / (2 pi). The Jacobian of
primal-dual Newton adds the term "primal_dual_direction" (``primal_dual_direction``; solvers.primal_dual says
why). A new model (the non-local fluidity) adds its terms here.
"""

from __future__ import annotations

from dataclasses import dataclass

from fem_couette._backend import dolfinx, ufl
from fem_couette.model.rheology import MuI, effective_viscosity


def radius(mesh):
    """r, the radial coordinate of the section, as a UFL expression."""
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
        """eta(|gamma_dot|^2, P) for the field ``omega`` and the pressure ``pressure``."""
        r = radius(omega.function_space.mesh)
        return effective_viscosity(self.law, strain_rate_squared(omega, r), pressure, self.kind, self.eps, exp=ufl.exp)


def fluidity_floor_rate(g, floor):
    """g+ = (g + sqrt(g^2 + 4 g_min^2)) / 2: the fluidity kept positive, g_min where g = 0 (a rigid zone's
    creep, like the local law's regularisation eps: g_min = eps / mu_s gives its rigid viscosity mu_s P / eps),
    and increasing in g (sqrt(g^2 + g_min^2), even in g, has a zero slope at g = 0, where a P1 undershoot of
    an exponential tail puts some nodes: Newton stalled there)."""
    return 0.5 * (g + ufl.sqrt(g**2 + 4 * floor**2))


def fluidity_friction(omega, g, r, floor, rate_floor):
    """mu = |gamma_dot| / g+, |gamma_dot| = sqrt(r^2 |grad Omega|^2 + rate_floor^2) (the floor, far below the
    rigid zones' creep, keeps the Jacobian finite where grad Omega = 0)."""
    rate = ufl.sqrt(r**2 * ufl.inner(ufl.grad(omega), ufl.grad(omega)) + rate_floor**2)
    return rate / fluidity_floor_rate(g, floor)


def excess(model, mu):
    """(mu - mu_s)^+ of a rheology.Fluidity, smoothed (its ``excess``), in UFL."""
    return model.excess(mu, ufl.ln, ufl.exp, abs, ufl.max_value)


def fluidity(omega, g, q, model, pressure, floor, rate_floor, weight, dx, r):
    """Term "fluidity" (the module's docstring), for the mixed unknown's parts ``omega``, ``g`` and the test
    function ``q``; ``model`` a rheology.Fluidity, ``r`` the radius."""
    mu = fluidity_friction(omega, g, r, floor, rate_floor)
    g_loc = model.local_fluidity(mu, pressure, excess(model, mu))
    return weight * (model.length_squared() * ufl.inner(ufl.grad(g), ufl.grad(q))
                     + model.distance(mu) * (g - g_loc) * q) * r * dx


def fluidity_momentum(omega, g, w, pressure, floor, dx, r):
    """Term "momentum" of the fluidity model: int (P / g+) r^2 grad(Omega) . grad(w) r dr dz."""
    return pressure / fluidity_floor_rate(g, floor) * r**2 * ufl.inner(ufl.grad(omega), ufl.grad(w)) * r * dx


def momentum(omega, w, eta, dx):
    """Term "momentum": int eta r^2 grad(Omega) . grad(w) r dr dz."""
    r = radius(omega.function_space.mesh)
    return eta * r**2 * ufl.inner(ufl.grad(omega), ufl.grad(w)) * r * dx


def inertia(rate, w, mass_density, dx):
    """Term "inertia": int phi rho_s r^2 dOmega/dt w r dr dz (``rate``: the time stepper's dOmega/dt)."""
    r = radius(w.ufl_function_space().mesh)
    return mass_density * r**2 * rate * w * r * dx


def source(f, w, dx):
    """Term "source": - int f w r dr dz (manufactured solutions only)."""
    r = ufl.SpatialCoordinate(dx.ufl_domain())[0]  # from the measure: w may be a part of a mixed test function
    return -f * w * r * dx


def weak_form(terms: dict):
    """F(Omega; w): the sum of the named terms a problem uses, e.g. {"momentum": ..., "inertia": ...}."""
    if not terms:
        raise ValueError("a weak form needs at least one term")
    forms = iter(terms.values())
    total = next(forms)
    for form in forms:
        total = total + form
    return total


def primal_dual_direction(omega, trial, w, direction, mu_s, pressure, eps, dx):
    """Jacobian term "primal_dual_direction" (solvers.primal_dual): with g = r grad(Omega), dg = r grad(trial),
    s = sqrt(|g|^2 + eps^2) and the direction lambda ~ g / s,

        int mu_s P / s [g (g.dg) / s^2 - (lambda (g.dg) + g (lambda.dg)) / (2 s)] . r grad(w) r dr dz,

    added to the exact Jacobian of "momentum" for the sqrt regularisation."""
    r = radius(omega.function_space.mesh)
    g, dg, gw = r * ufl.grad(omega), r * ufl.grad(trial), r * ufl.grad(w)
    s = ufl.sqrt(ufl.inner(g, g) + eps**2)
    return mu_s * pressure / s * ufl.inner(
        g * ufl.inner(g, dg) / s**2 - (direction * ufl.inner(g, dg) + g * ufl.inner(direction, dg)) / (2 * s),
        gw) * r * dx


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
