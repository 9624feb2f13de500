"""Pressure: hydrostatic, and the centripetal part of the paper's flat-surface model.

    P(r, z) = phi rho_s g (H - z) + p_surface + phi rho_s int_0^r Omega(r', z)^2 r' dr'

The centripetal integral is non-local in r, so it is not differentiated into the Newton Jacobian: it is
updated by a fixed point (Picard) between Newton solves; the contraction factor is of the order of the
Froude number Omega_0^2 R_s / g.
"""

from __future__ import annotations

import math

import numpy as np

from fem_couette._backend import MPI, dolfinx
from fem_couette.discretisation.sampling import PointSampler, tensor_points


class CentripetalPressure:
    """P_c = phi rho_s int_{R_i}^r Omega^2 r' dr' held in a Lagrange Function of the degree of Omega (R_i = 0:
    the axis; with an inner cylinder the flat surface's constant is chosen so that P_c = 0 on it).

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
        self.sampler = PointSampler(V.mesh, tensor_points(self.r, self.z))
        coords = V.tabulate_dof_coordinates()[:, :2]
        self.dof_r = np.clip(coords[:, 0], self.r[0], self.r[-1])
        self.dof_z = np.clip(coords[:, 1], self.z[0], self.z[-1])
        self.restart()

    def values(self) -> np.ndarray:
        """phi rho_s int_0^r Omega^2 r' dr' at the dofs, for the current Omega."""
        r, z = self.r, self.z
        integrand = self.sampler(self.omega).reshape(len(z), len(r)) ** 2 * r[None, :]  # (n_z+1, n_r+1)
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

    def restart(self, relaxation: float = 1.0) -> None:
        """Start a new fixed-point loop (forget the previous residual of Aitken's relaxation).

        The first step is a full one: the contraction factor is of the order of the Froude number, so a full
        step leaves a fraction ~Fr of the change where a half step leaves half of it (tests/test_split_bottom.py
        checks the fraction; the Newton iterations it saves: benchmarks/newton.md, hard_cases.md)."""
        self._relaxation, self._residual = relaxation, None

    def update(self) -> float:
        """One relaxed Picard step P_c <- P_c + w (G(Omega) - P_c); returns max |G(Omega) - P_c| (Pa).

        w by Aitken's dynamic relaxation (Irons & Tuck): w_k = -w_{k-1} r_{k-1}.(r_k - r_{k-1}) / |r_k - r_{k-1}|^2.
        Plain Picard (w = 1 throughout) diverges once the Froude number Omega_0^2 R_s / g nears 1 (the 10 rad/s
        cases of benchmarks/hard_cases.md); relaxed, it converges.
        """
        comm = self.omega.function_space.mesh.comm
        residual = self.values() - self.field.x.array
        if self._residual is not None:
            n_owned = self.field.function_space.dofmap.index_map.size_local
            dr = residual[:n_owned] - self._residual[:n_owned]
            numerator = comm.allreduce(float(self._residual[:n_owned] @ dr), op=MPI.SUM)
            denominator = comm.allreduce(float(dr @ dr), op=MPI.SUM)
            if denominator > 0:
                self._relaxation = float(np.clip(-self._relaxation * numerator / denominator, 0.05, 1.5))
        self._residual = residual
        self._step = self._relaxation * residual
        self.field.x.array[:] += self._step
        return comm.allreduce(float(np.max(np.abs(residual), initial=0.0)), op=MPI.MAX)

    def shorten(self, factor: float = 0.5) -> None:
        """Take back part of the last update: P_c <- P_c - (1 - factor) w r, the relaxation scaled alike (the
        step that a re-solve could not follow, solvers.steady._converge_centripetal)."""
        self.field.x.array[:] -= (1.0 - factor) * self._step
        self._step *= factor
        self._relaxation *= factor
