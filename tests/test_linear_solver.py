"""solvers.newton.lu_options: which sparse LU factorises Newton's systems, and with which ordering
(benchmarks/lu_ordering.md measures why)."""

from __future__ import annotations

import numpy as np
import pytest

import fem_couette  # noqa: F401  (imports the backend in the right order)
from fem_couette._backend import MPI, PETSc, dolfinx, ufl
from fem_couette.solvers import newton as newton_module
from fem_couette.solvers.newton import Newton


def _solved(cells: int, petsc_options: dict | None = None, amf: bool = False):
    """Newton on -div((1 + u^2) grad u) = 1, u = 0 on the boundary of the unit square (P2): the solver and u."""
    mesh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, cells, cells)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 2))
    u, w = dolfinx.fem.Function(V), ufl.TestFunction(V)
    dx = ufl.dx(metadata={"quadrature_degree": 6})
    F = ((1 + u**2) * ufl.inner(ufl.grad(u), ufl.grad(w)) - w) * dx
    facets = dolfinx.mesh.locate_entities_boundary(mesh, 1, lambda x: np.full(x.shape[1], True))
    bc = dolfinx.fem.dirichletbc(0.0, dolfinx.fem.locate_dofs_topological(V, 1, facets), V)
    solver = Newton(F, u, [bc], atol=1e-11, petsc_options=petsc_options, amf=amf)
    assert solver.solve().converged
    return solver, u


def _factor(solver: Newton):
    pc = solver.snes.getKSP().getPC()
    return pc.getFactorSolverType(), pc.getFactorMatrix()


def test_mumps_orders_by_amf_where_asked_below_the_large_system_size(monkeypatch):
    """A system of 2401 unknowns (above SMALL_SYSTEM): MUMPS with its automatic ordering (ICNTL(7) = 7, its
    default), with amf ICNTL(7) = 2 (AMF), and with amf above LARGE_SYSTEM the automatic one again; the same
    solution to round-off."""
    automatic, u_auto = _solved(24)
    package, factor = _factor(automatic)
    assert package == "mumps"
    assert factor.getMumpsIcntl(7) == 7
    amf, u_amf = _solved(24, amf=True)
    assert _factor(amf)[1].getMumpsIcntl(7) == newton_module.AMF == 2
    assert np.allclose(u_amf.x.array, u_auto.x.array, rtol=0, atol=1e-12 * np.abs(u_auto.x.array).max())
    monkeypatch.setattr(newton_module, "LARGE_SYSTEM", 1000)
    assert _factor(_solved(24, amf=True)[0])[1].getMumpsIcntl(7) == 7


def test_the_users_ordering_and_package_come_first():
    """solver.petsc_options win: an ICNTL(7) of the user's own is MUMPS's; with PETSc's LU asked for, no MUMPS
    option is set (PETSc would warn at exit of an option never read)."""
    chosen, _ = _solved(24, {"mat_mumps_icntl_7": 5}, amf=True)
    assert _factor(chosen)[1].getMumpsIcntl(7) == 5
    options = newton_module.lu_options(_solved(24)[1], {"pc_factor_mat_solver_type": "petsc"}, amf=True)
    assert options["pc_factor_mat_solver_type"] == "petsc"
    assert not any(key.startswith("mat_mumps") for key in options)


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="PETSc's own LU is serial")
def test_a_small_serial_system_is_factorised_by_petscs_own_lu():
    small, _ = _solved(8, amf=True)  # 289 unknowns
    assert _factor(small)[0] == "petsc"
    assert newton_module.lu_options(small.u, amf=True)["pc_factor_mat_ordering_type"] == "nd"
    assert PETSc.Options().hasName(small.snes.getOptionsPrefix() + "mat_mumps_icntl_7") is False
