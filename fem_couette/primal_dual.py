"""Primal-dual Newton for the yield part of the regularised mu(I) law (Chan, Golub & Mulet's idea for TV).

The sqrt-regularised stress splits into a yield part and a smooth rate part,

    tau = mu_s P g / s + (mu(s) - mu_s) P g / s,    g = r grad(Omega),  s = sqrt(|g|^2 + eps^2).

Primal Newton linearises g / s, whose Jacobian (I - g g^T / s^2) / s has the eigenvalue eps^2 / s^3 along g:
where |g| >> eps the linear model is nearly singular, predicts huge steps, and the line search crawls
(10-30 iterations per continuation stage). Here the direction lambda ~ g / s is a separate unknown at the
quadrature points, |lambda| <= 1, eliminated locally. The condensed Newton step solves

    J_lambda dOmega = -F(Omega),  J_lambda = J_exact + int mu_s P / s [g (g.dg) / s^2
                                                    - (lambda (g.dg) + g (lambda.dg)) / (2 s)] . r grad(w) r dr dz,

(dg = r grad(dOmega); the yield block symmetrised, positive semi-definite for |lambda| <= 1), with the right-hand
side the ordinary residual, so a converged Omega solves the ordinary problem. After each step

    lambda <- P_1[ g/s + (dg - lambda (g.dg)/s) / s ]   (g, s, lambda of the previous iterate; P_1 scales
                                                           lambda back to |lambda| <= 1),

The first step of a solve that resumes from a converged field of a slightly changed problem (a fixed-point
update of the pressure) starts from lambda = g / s: it is then the primal Newton step, which converges in 1-3
steps from so close. A solve from a field that is further off (a new regularisation, a neighbouring scene, a
coarser mesh) starts from lambda = 0: the yield block is then mu_s P / s dg, the lagged-viscosity (Kacanov)
step, which cannot overshoot where the primal step would. paper scenes, warm from H - 1 %: 18-20 -> 9-14
Newton iterations at the target; cold continuations unchanged (benchmarks/newton.md).
"""

from __future__ import annotations

import basix.ufl
import numpy as np

from ._backend import JIT_OPTIONS, dolfinx, ufl
from .weakform import radius


class DualDirection:
    """lambda on the quadrature points of ``dx`` and the forms and update that use it."""

    def __init__(self, omega: dolfinx.fem.Function, mu_s: float, pressure, eps, quadrature_degree: int):
        mesh = omega.function_space.mesh
        element = basix.ufl.quadrature_element(mesh.basix_cell(), value_shape=(2,), degree=quadrature_degree)
        Q = dolfinx.fem.functionspace(mesh, element)
        self.omega = omega
        self.direction = dolfinx.fem.Function(Q, name="lambda")
        self.previous = dolfinx.fem.Function(omega.function_space)
        self.step = dolfinx.fem.Function(omega.function_space)
        self.mu_s, self.pressure, self.eps = mu_s, pressure, eps
        r = radius(mesh)

        g = r * ufl.grad(self.previous)
        s = ufl.sqrt(ufl.inner(g, g) + eps**2)
        dg = r * ufl.grad(self.step)
        lam = self.direction
        points = Q.element.interpolation_points
        self._primal = dolfinx.fem.Expression(g / s, points, jit_options=JIT_OPTIONS)
        self._updated = dolfinx.fem.Expression(g / s + (dg - lam * ufl.inner(g, dg) / s) / s, points,
                                               jit_options=JIT_OPTIONS)
        self.dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": quadrature_degree,
                                                           "quadrature_rule": "default"})

    def jacobian(self, residual, w):
        """J_lambda: the exact Jacobian of ``residual`` with the yield block's rank-one term in lambda."""
        omega, lam = self.omega, self.direction
        trial = ufl.TrialFunction(omega.function_space)
        r = radius(omega.function_space.mesh)
        g, dg, gw = r * ufl.grad(omega), r * ufl.grad(trial), r * ufl.grad(w)
        s = ufl.sqrt(ufl.inner(g, g) + self.eps**2)
        correction = self.mu_s * self.pressure / s * ufl.inner(
            g * ufl.inner(g, dg) / s**2 - (lam * ufl.inner(g, dg) + g * ufl.inner(lam, dg)) / (2 * s), gw) * r
        return ufl.derivative(residual, omega, trial) + correction * self.dx

    def start(self, x, resume: bool) -> None:
        """First step of a solve from the iterate held in the PETSc vector ``x``: lambda = g / s if ``resume``,
        else 0 (see the module's docstring)."""
        dolfinx.fem.petsc.assign(x, self.previous)
        self.previous.x.scatter_forward()
        if resume:
            self.direction.interpolate(self._primal)
        else:
            self.direction.x.array[:] = 0.0

    def advance(self, x) -> None:
        """lambda after the step from self.previous to the iterate ``x``, projected to |lambda| <= 1."""
        dolfinx.fem.petsc.assign(x, self.step)
        self.step.x.scatter_forward()
        self.step.x.array[:] -= self.previous.x.array
        self.direction.interpolate(self._updated)
        lam = self.direction.x.array.reshape(-1, 2)
        lam /= np.maximum(1.0, np.linalg.norm(lam, axis=1))[:, None]
        self.previous.x.array[:] += self.step.x.array
