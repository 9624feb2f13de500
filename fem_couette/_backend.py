"""Import DOLFINx and PETSc in the right order.

The PyPI wheel ``dolfinx-solver-real`` must be imported before ``dolfinx`` and ``petsc4py`` so that its bundled
PETSc is the one loaded. A distribution's DOLFINx (>= 0.10) has no such module and works as it is.
"""

try:  # noqa: SIM105 - the wheel is optional
    import dolfinx_solver  # noqa: F401
except ImportError:
    pass

import os
from pathlib import Path

import petsc4py  # noqa: E402

# PETSc starts without its signal handlers (they turned a closed pipe into an MPI_Abort banner, and a SIGTERM
# into a crash report or a segfault inside libpetsc) and without reading sys.argv (fem-couette parses its
# command line itself and hands PETSc options over per solver, checked: solver.check_petsc_options).
# Where PETSc is already initialised by the caller, this changes nothing.
petsc4py.init(["fem-couette", "-no_signal_handler"])

import dolfinx  # noqa: E402
import dolfinx.fem.petsc  # noqa: E402,F401
import dolfinx.io.gmsh  # noqa: E402,F401 - Gmsh itself is imported only when a mesh is made
import ufl  # noqa: E402
from mpi4py import MPI  # noqa: E402
from petsc4py import PETSc  # noqa: E402

from fem_couette import _jit_cache  # noqa: E402

__all__ = ["JIT_OPTIONS", "MPI", "PETSc", "dolfinx", "ufl"]

# The compiled kernels of fem-couette live in a cache of their own (FEM_COUETTE_JIT_CACHE, default
# ~/.cache/fem-couette/jit). FFCx looks a compiled form up by listing its cache directory on every form() and
# Expression(): in a shared ~/.cache/fenics of 5000 files that listing took 4.4 ms per form, here 0.5 ms,
# with five forms per solve (benchmarks/work_precision.md).
#
# The kernels are compiled with -O3 -ffast-math (DOLFINx's default: -O2): the forms of the mu(I) law and of the
# fluidity are dominated by exp, log, sqrt and pow at each quadrature point, which GCC then vectorises through
# glibc's vector maths library (libmvec), and vectorises nothing at -O2. benchmarks/compiler_flags.md measures
# assembly and whole solves with both, in one run, and how far their quantities differ. No -march=native: a
# cache on a home shared by machines of different CPUs would hand one machine's instructions to another.
# Compile flags only: the kernels' shared objects are linked without -ffast-math, so they do not carry GCC's
# crtfastmath (which would set flush-to-zero for the whole process, PETSc and MUMPS included).
# Not kept: -march=x86-64-v3 (AVX2 and FMA: libmvec's 4-wide maths) where the CPU has it. FFCx puts the compile
# arguments into a kernel's cache name, so a machine without them would not load such a kernel; but measured on
# benchmarks/compiler_flags.py's three solves (medians of 3, alternated, one run) the assembly took 0.89-0.96
# of its time under -O3 -ffast-math alone and the solves 0.94-0.98 of theirs (the non-local one's steps moved
# by round-off, 111 against 107): less than these machines' noise between runs
COMPILE_ARGS = ["-O3", "-ffast-math", "-g0"]
JIT_OPTIONS = {"cache_dir": os.environ.get("FEM_COUETTE_JIT_CACHE",
                                           str(Path("~/.cache/fem-couette/jit").expanduser())),
               "cffi_extra_compile_args": COMPILE_ARGS}

# a run killed while it compiles must not break the later runs' compiles of that kernel (_jit_cache says how)
_jit_cache.install(lambda: JIT_OPTIONS["cache_dir"])
