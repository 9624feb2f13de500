"""solvers.newton.factorisation_options: which sparse factorisation (LU, or L D L^T for a symmetric Jacobian)
factorises Newton's systems, and with which ordering (benchmarks/lu_ordering.md and
benchmarks/symmetric_factorisation.md measure why)."""

from __future__ import annotations

import numpy as np
import pytest

import fem_couette  # noqa: F401  (imports the backend in the right order)
from fem_couette._backend import MPI, PETSc, dolfinx, ufl
from fem_couette.solvers import newton as newton_module
from fem_couette.solvers.newton import Newton


def _solved(cells: int, petsc_options: dict | None = None, amf: bool = False, symmetric: bool = False,
            scaled: bool = True):
    """Newton on -div((1 + |grad u|^2) grad u) = 1, u = 0 on the boundary of the unit square (P2), whose Jacobian
    is symmetric (the stress is the gradient of (|grad u|^2 + |grad u|^4 / 2) / 2): the solver and u."""
    mesh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, cells, cells)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 2))
    u, w = dolfinx.fem.Function(V), ufl.TestFunction(V)
    dx = ufl.dx(metadata={"quadrature_degree": 6})
    F = ((1 + ufl.inner(ufl.grad(u), ufl.grad(u))) * ufl.inner(ufl.grad(u), ufl.grad(w)) - w) * dx
    facets = dolfinx.mesh.locate_entities_boundary(mesh, 1, lambda x: np.full(x.shape[1], True))
    bc = dolfinx.fem.dirichletbc(0.0, dolfinx.fem.locate_dofs_topological(V, 1, facets), V)
    solver = Newton(F, u, [bc], atol=1e-11, petsc_options=petsc_options, amf=amf, symmetric=symmetric,
                    scaled=scaled)
    assert solver.solve().converged
    return solver, u


def _factor(solver: Newton):
    pc = solver.snes.getKSP().getPC()
    return pc.getFactorSolverType(), pc.getFactorMatrix()


def test_mumps_orders_by_amf_where_asked_below_the_large_system_size(monkeypatch):
    """A system of 4225 unknowns (above SMALL_SYSTEM): MUMPS with its automatic ordering (ICNTL(7) = 7, its
    default), with amf ICNTL(7) = 2 (AMF), and with amf above LARGE_SYSTEM the automatic one again; the same
    solution to round-off."""
    automatic, u_auto = _solved(32)
    package, factor = _factor(automatic)
    assert package == "mumps"
    assert factor.getMumpsIcntl(7) == 7
    amf, u_amf = _solved(32, amf=True)
    assert _factor(amf)[1].getMumpsIcntl(7) == newton_module.AMF == 2
    assert np.allclose(u_amf.x.array, u_auto.x.array, rtol=0, atol=1e-12 * np.abs(u_auto.x.array).max())
    monkeypatch.setattr(newton_module, "LARGE_SYSTEM", 1000)
    assert _factor(_solved(32, amf=True)[0])[1].getMumpsIcntl(7) == 7


def test_the_users_ordering_and_package_come_first():
    """solver.petsc_options win: an ICNTL(7) of the user's own is MUMPS's, and asks for MUMPS where PETSc's own
    would factorise by size; with PETSc's LU asked for, no MUMPS option is set (PETSc would warn at exit of an
    option never read)."""
    chosen, _ = _solved(32, {"mat_mumps_icntl_7": 5}, amf=True)
    assert _factor(chosen)[1].getMumpsIcntl(7) == 5
    small, _ = _solved(8, {"mat_mumps_icntl_7": 5}, symmetric=True)  # PETSc's own by size: MUMPS, as asked
    assert _factor(small)[0] == "mumps" and _factor(small)[1].getMumpsIcntl(7) == 5
    options = newton_module.factorisation_options(_solved(32)[1], {"pc_factor_mat_solver_type": "petsc"}, amf=True)
    assert options["pc_factor_mat_solver_type"] == "petsc"
    assert not any(key.startswith("mat_mumps") for key in options)


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="PETSc's own LU is serial")
def test_a_small_serial_system_is_factorised_by_petscs_own_lu():
    small, _ = _solved(8, amf=True)  # 289 unknowns
    assert _factor(small)[0] == "petsc"
    assert newton_module.factorisation_options(small.u, amf=True)["pc_factor_mat_ordering_type"] == "nd"
    assert PETSc.Options().hasName(small.snes.getOptionsPrefix() + "mat_mumps_icntl_7") is False


@pytest.mark.parametrize("cells", [8, 32])  # 289 unknowns (PETSc's own in serial) and 4225 (MUMPS)
def test_a_symmetric_jacobian_is_factorised_as_ldlt_to_the_same_solution(cells):
    """symmetric: PETSc's Cholesky (L D L^T), its factor stored as a symmetric (upper) matrix by PETSc's own
    and MUMPS alike; the same Newton iterates to round-off as LU's, so the same iterations and solution."""
    lu, u_lu = _solved(cells)
    ldlt, u_ldlt = _solved(cells, symmetric=True)
    assert lu.snes.getKSP().getPC().getType() == "lu"
    assert ldlt.snes.getKSP().getPC().getType() == "cholesky"
    package, factor = _factor(ldlt)
    assert package == _factor(lu)[0]
    if package == "petsc":
        assert factor.getType() == "seqsbaij"
    assert ldlt.snes.getIterationNumber() == lu.snes.getIterationNumber()
    assert np.allclose(u_ldlt.x.array, u_lu.x.array, rtol=0, atol=1e-12 * np.abs(u_lu.x.array).max())


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="PETSc's own factorisation is serial")
def test_lu_asked_for_on_a_symmetric_system_takes_lus_package_threshold():
    """A symmetric system of 3249 unknowns (between SMALL_SYSTEM and SMALL_SYMMETRIC_SYSTEM): L D L^T by PETSc's
    own; with pc_type = lu from the user, LU by MUMPS, as for any LU system of that size."""
    assert newton_module.SMALL_SYSTEM < 3249 < newton_module.SMALL_SYMMETRIC_SYSTEM
    ldlt, _ = _solved(28, symmetric=True)
    assert _factor(ldlt)[0] == "petsc" and ldlt.snes.getKSP().getPC().getType() == "cholesky"
    lu, _ = _solved(28, {"pc_type": "lu"}, symmetric=True)
    assert _factor(lu)[0] == "mumps" and lu.snes.getKSP().getPC().getType() == "lu"


def test_unscaled_is_mumps_without_scaling_to_the_same_solution():
    """scaled=False (the enriched error bars' solve): MUMPS's ICNTL(8) = 0, where it scales by default
    (ICNTL(8) = 77, its automatic choice); the same iterates to round-off. PETSc's own gets no MUMPS option."""
    scaled, u_scaled = _solved(32, symmetric=True)
    unscaled, u_unscaled = _solved(32, symmetric=True, scaled=False)
    assert _factor(scaled)[1].getMumpsIcntl(8) == 77
    assert _factor(unscaled)[1].getMumpsIcntl(8) == newton_module.UNSCALED == 0
    assert unscaled.snes.getIterationNumber() == scaled.snes.getIterationNumber()
    assert np.allclose(u_unscaled.x.array, u_scaled.x.array, rtol=0, atol=1e-12 * np.abs(u_scaled.x.array).max())
    if MPI.COMM_WORLD.size == 1:
        small = newton_module.factorisation_options(_solved(8)[1], scaled=False, symmetric=True)
        assert small["pc_factor_mat_solver_type"] == "petsc" and not any(k.startswith("mat_mumps") for k in small)
