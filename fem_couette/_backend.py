"""Import DOLFINx and PETSc in the right order.

The PyPI wheel ``dolfinx-solver-real`` must be imported before ``dolfinx`` and ``petsc4py`` so that its bundled
PETSc is the one loaded. A distribution's DOLFINx (>= 0.10) has no such module and works as it is.
"""

try:  # noqa: SIM105 - the wheel is optional
    import dolfinx_solver  # noqa: F401
except ImportError:
    pass

import dolfinx  # noqa: E402
import dolfinx.fem.petsc  # noqa: E402,F401
import ufl  # noqa: E402
from mpi4py import MPI  # noqa: E402
from petsc4py import PETSc  # noqa: E402

__all__ = ["MPI", "PETSc", "dolfinx", "ufl"]
