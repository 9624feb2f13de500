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
step, which cannot overshoot where the primal step would (the iteration counts of both starts:
benchmarks/newton.md).
"""

from __future__ import annotations

import basix.ufl
import numpy as np

from fem_couette._backend import dolfinx, ufl
from fem_couette.discretisation.mesh import affine_maps
from fem_couette.model import forms


class DualDirection:
    """lambda on the quadrature points of ``dx`` and the forms and update that use it.

    g = r grad(Omega) at the quadrature points is evaluated with NumPy from the reference basis gradients and
    each (affine) cell's inverse Jacobian, not through two compiled dolfinx Expressions: compiling (or looking
    up) those cost ~12 ms per solve, ~10 % of a ~500-dof solve (benchmarks/work_precision.md).
    """

    def __init__(self, omega: dolfinx.fem.Function, mu_s: float, pressure, eps, quadrature_degree: int):
        mesh = omega.function_space.mesh
        element = basix.ufl.quadrature_element(mesh.basix_cell(), value_shape=(2,), degree=quadrature_degree)
        Q = dolfinx.fem.functionspace(mesh, element)
        self.omega = omega
        self.direction = dolfinx.fem.Function(Q, name="lambda")
        self.mu_s, self.pressure, self.eps = mu_s, pressure, eps
        self.dx = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": quadrature_degree,
                                                           "quadrature_rule": "default"})
        V = omega.function_space
        points = Q.element.interpolation_points  # the quadrature points of dx, in the reference cell
        # d(phi_k)/dX_i at the points, (2, points, dofs); the cell's map x = x0 + J X
        self._basis_gradients = V.element.basix_element.tabulate(1, points)[1:3, :, :, 0].copy()
        x0, e1, e2, det = affine_maps(mesh)  # J = [e1 e2]
        # J^-T = [[e2_z, -e1_z], [-e2_r, e1_r]] / det, one column per cell: grad_x = J^-T grad_X
        self._inverse_transpose = [(e2[:, 1] / det)[:, None], (-e1[:, 1] / det)[:, None],
                                   (-e2[:, 0] / det)[:, None], (e1[:, 0] / det)[:, None]]
        self._radius = x0[:, 0:1] + e1[:, 0:1] * points[None, :, 0] + e2[:, 0:1] * points[None, :, 1]
        self._cell_dofs = V.dofmap.list
        block = Q.dofmap.list.astype(np.intp)  # (cells, points): block indices of lambda's two components
        self._lambda_dofs = (2 * block, 2 * block + 1)
        self._g = None  # g of the previous iterate
        self._work = dolfinx.fem.Function(V)

    def jacobian(self, residual, w):
        """J_lambda: the exact Jacobian of ``residual`` plus the term "primal_dual_direction" (model.forms)."""
        omega = self.omega
        trial = ufl.TrialFunction(omega.function_space)
        return ufl.derivative(residual, omega, trial) + forms.primal_dual_direction(
            omega, trial, w, self.direction, self.mu_s, self.pressure, self.eps, self.dx)

    def scaled_gradient(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """g = r grad(u) at the quadrature points of every local cell, as its r and z components (cells, points),
        for the dof values ``values`` of a Function in Omega's space. Matrix products and whole-array operations:
        an update costs what the compiled Expression did at ~600 dofs (0.25 ms) and 1.4x on the 72 x 72 P1 grid
        (~2 ms of a ~45 ms Newton step); with einsum and 2-D gathers it was 4x."""
        u = values[self._cell_dofs]
        d_r, d_z = u @ self._basis_gradients[0].T, u @ self._basis_gradients[1].T  # reference gradient
        m_rr, m_rz, m_zr, m_zz = self._inverse_transpose
        return self._radius * (m_rr * d_r + m_rz * d_z), self._radius * (m_zr * d_r + m_zz * d_z)

    def _set(self, lam_r: np.ndarray, lam_z: np.ndarray) -> None:
        """lambda <- (lam_r, lam_z), scaled back to |lambda| <= 1."""
        scale = np.maximum(1.0, np.sqrt(lam_r**2 + lam_z**2))
        array = self.direction.x.array
        array[self._lambda_dofs[0]] = lam_r / scale
        array[self._lambda_dofs[1]] = lam_z / scale

    def start(self, x, resume: bool) -> None:
        """First step of a solve from the iterate held in the PETSc vector ``x``: lambda = g / s if ``resume``,
        else 0 (see the module's docstring)."""
        self._g = self.scaled_gradient(self._local(x))
        if resume:
            g_r, g_z = self._g
            s = np.sqrt(g_r**2 + g_z**2 + float(self.eps.value) ** 2)
            self._set(g_r / s, g_z / s)
        else:
            self.direction.x.array[:] = 0.0

    def advance(self, x) -> None:
        """lambda <- P_1[g/s + (dg - lambda (g.dg)/s)/s] after the step to the iterate ``x`` (g, s, lambda of
        the previous iterate), projected to |lambda| <= 1."""
        (g_r, g_z), g_new = self._g, self.scaled_gradient(self._local(x))
        dg_r, dg_z = g_new[0] - g_r, g_new[1] - g_z
        s = np.sqrt(g_r**2 + g_z**2 + float(self.eps.value) ** 2)
        array = self.direction.x.array
        projection = (g_r * dg_r + g_z * dg_z) / s
        self._set((g_r + dg_r - array[self._lambda_dofs[0]] * projection) / s,
                  (g_z + dg_z - array[self._lambda_dofs[1]] * projection) / s)
        self._g = g_new

    def _local(self, x) -> np.ndarray:
        """Omega's dof values, ghosts included, from the PETSc vector ``x``."""
        dolfinx.fem.petsc.assign(x, self._work)
        self._work.x.scatter_forward()
        return self._work.x.array
