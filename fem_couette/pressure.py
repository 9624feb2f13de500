"""Pressure: hydrostatic, and the centripetal part of the paper's flat-surface model.

    P(r, z) = phi rho_s g (H - z) + p_surface + phi rho_s int_0^r Omega(r', z)^2 r' dr'

The centripetal integral is non-local in r, so it is not differentiated into the Newton Jacobian: it is
updated by a fixed point (Picard) between Newton solves; the contraction factor is of the order of the
Froude number Omega_0^2 R_s / g.
"""

from __future__ import annotations

import math

import numpy as np

from ._backend import dolfinx
from .sampling import grid


class CentripetalPressure:
    """P_c = phi rho_s int_0^r Omega^2 r' dr' held in a Lagrange Function of the degree of Omega.

    The integral is taken on a tensor grid (spacing ``spacing``) by the trapezoidal rule, and from the last
    grid node to each dof by the same rule with Omega^2 r interpolated linearly; between grid rows it is
    interpolated linearly in z. For rigid rotation (Omega^2 r linear in r, constant in z) this is exact.
    """

    def __init__(self, omega: dolfinx.fem.Function, volume_fraction: float, grain_density: float,
                 outer_radius: float, fill_height: float, spacing: float, inner_radius: float = 0.0):
        V = omega.function_space
        self.omega = omega
        self.field = dolfinx.fem.Function(V, name="centripetal_pressure")
        self.density = volume_fraction * grain_density
        n_r = max(2, math.ceil((outer_radius - inner_radius) / spacing))
        n_z = max(2, math.ceil(fill_height / spacing))
        self.r = np.linspace(inner_radius, outer_radius, n_r + 1)
        self.z = np.linspace(0.0, fill_height, n_z + 1)
        coords = V.tabulate_dof_coordinates()[:, :2]
        self.dof_r = np.clip(coords[:, 0], self.r[0], self.r[-1])
        self.dof_z = np.clip(coords[:, 1], self.z[0], self.z[-1])

    def values(self) -> np.ndarray:
        """phi rho_s int_0^r Omega^2 r' dr' at the dofs, for the current Omega."""
        r, z = self.r, self.z
        integrand = grid(self.omega, r, z) ** 2 * r[None, :]  # (n_z+1, n_r+1)
        cumulative = np.zeros_like(integrand)
        cumulative[:, 1:] = np.cumsum(0.5 * (integrand[:, 1:] + integrand[:, :-1]) * np.diff(r)[None, :], axis=1)
        i = np.clip(np.searchsorted(r, self.dof_r, side="right") - 1, 0, len(r) - 2)
        j = np.clip(np.searchsorted(z, self.dof_z, side="right") - 1, 0, len(z) - 2)
        t = (self.dof_r - r[i]) / (r[i + 1] - r[i])
        s = (self.dof_z - z[j]) / (z[j + 1] - z[j])

        def row(k):
            g0, g1 = integrand[k, i], integrand[k, i + 1]
            g_dof = (1 - t) * g0 + t * g1
            return cumulative[k, i] + 0.5 * (g0 + g_dof) * (self.dof_r - r[i])

        return self.density * ((1 - s) * row(j) + s * row(j + 1))

    def update(self) -> float:
        """Recompute P_c from Omega; returns max |change| over all ranks (Pa)."""
        new = self.values()
        change = np.max(np.abs(new - self.field.x.array), initial=0.0)
        self.field.x.array[:] = new
        comm = self.omega.function_space.mesh.comm
        from mpi4py import MPI
        return comm.allreduce(change, op=MPI.MAX)
