"""Sweeps: one or more scene keys over a list or a range, each case warm-started from its neighbour.

    fem-couette sweep SCENE --vary geometry.fill_height=0.39:0.84:0.01*R_s --out sweeps/h

Values (:func:`parse_vary`): ``a:b:step`` (b included within round-off; a negative step sweeps downwards),
``a,b,c``, or one value, with an optional unit suffix ``*R_s`` (times geometry.disc_radius) or ``*d`` (times
material.grain_diameter). Several keys make the Cartesian product, the last key running fastest.

Continuation in the swept parameter. Each case starts from the converged Omega of its chain neighbour (the
case before it along the last key; the first case of a row from the first case of the previous row, and so
on: the neighbour always differs in one key by one step), transferred onto its own mesh and solved directly
at the target regularisation (``fem_couette.solve(scene, initial=...)``, which falls back to the full
continuation by itself). The first case of a chain starts from rest; ``warm=False`` (``--cold``) starts every
case from rest. A neighbour that did not converge gives no start: the next case starts from rest. After a
non-local case whose warm start failed (its path from rest ran after it: warm_fallback), the rest of the chain
starts from rest (studies.sweep.chain says why).

Store. Every finished case is written atomically to OUT/cases/KEY/ (solution.xdmf + .h5 with the P1 fields of
``fem-couette solve``, results.json as there, case.json: this case's row, omega.npz: the Omega dofs and their
mesh, from which a later run restarts the chain). KEY is a hash of the resolved scene (scene.to_dict(), JSON,
sorted keys) and of how the case was started: "cold", or "warm from KEY'" with the neighbour's KEY', so a
decreasing sweep never reuses the warm cases of an increasing one (hysteresis), while both share cold cases.
A re-run skips every stored case; where the neighbour of the next case is stored but not in memory (a
resumed run), its field is reloaded from omega.npz, so that a resumed sweep follows the same chain, with the
same keys, as an uninterrupted one. (If omega.npz is missing or unreadable, the case starts from rest and is
stored under its cold key.) A case that failed to converge is stored too, as case.json with its diagnosis
(delete the folder to retry it); an unexpected error (memory, ...) is a row but is not stored, and is retried.
Ctrl-C, SIGTERM or a killed process loses no finished case: a case folder appears only complete (it is staged
in OUT/cases/.fem-couette-stage-* and renamed into place; an interrupted stage is removed then, or by the next
run), and the tables are rewritten after every case and, on Ctrl-C or SIGTERM, once more from what is stored.
OUT follows the rule of fem_couette.folders: one sweep at a time (a second one is refused while the first
holds the store's lock), and nothing but the store's own files is ever replaced.

Parallel. ``processes=N`` splits the ordered cases into N contiguous chunks, each one chain in its own process
(multiprocessing, spawn; MPI.COMM_SELF); the first case of each chunk starts from rest (so its key, and
Newton's path, differ from a serial sweep; the results agree to the solver tolerance). Under ``mpiexec -n K``
(processes = 1) every case is solved with ``comm`` (COMM_WORLD): the same chain and keys as in serial.

Output. OUT/sweep.csv and OUT/sweep.json: one row per case in sweep order (see ROW_KEYS); OUT/sweep.xdmf: one
temporal collection, time = case index, whose grids reference each case's own solution.h5 (each case has its
own mesh when H changes): ParaView (Xdmf3ReaderT) steps through the sweep with Omega, u_theta, strain_rate,
inertial_number, mu, eta and pressure. Failed cases have no fields and no time step.
"""

from __future__ import annotations

from pathlib import Path

from fem_couette._backend import MPI
from fem_couette.interrupts import interrupt_deferred, signal_number
from fem_couette.model.scene import Scene, SceneError
from fem_couette.output import folders
from fem_couette.studies.sweep.chain import run_chain, stored_rows
from fem_couette.studies.sweep.plan import Case, case_key, chunks, parse_values, parse_vary, plan
from fem_couette.studies.sweep.processes import run_processes
from fem_couette.studies.sweep.store import FIELD_FILES, ROW_KEYS
from fem_couette.studies.sweep.tables import Progress, Tables, duration


class Interrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM (``signum``) during a sweep: ``stored`` of ``total`` cases are in OUT/cases and in
    the tables."""

    def __init__(self, stored: int, total: int, out: Path, signum: int = 2):
        super().__init__(stored, total, out, signum)
        self.stored, self.total, self.out, self.signum = stored, total, out, signum

    def __str__(self) -> str:
        return (f"interrupted: {self.stored} of {self.total} cases are stored in {self.out / 'cases'} and listed "
                f"in {self.out / 'sweep.csv'}; run the same sweep again to resume")


TABLE_FILES = ("sweep.csv", "sweep.xdmf", "sweep.json")  # and cases/: folders.OUTPUTS["sweep"]


def run(scene: Scene, vary: list[tuple[str, list[float]]], out, processes: int = 1, warm: bool = True,
        comm=MPI.COMM_WORLD, log=None, force: bool = False) -> list[dict]:
    """Run (or resume) a sweep; returns its rows in sweep order, also written to OUT/sweep.{csv,json,xdmf}.

    ``vary``: [(key, values), ...] as parse_vary gives them (the Cartesian product, the last key fastest).
    ``out``: the store, a path or an open folders.OutputFolder (the rule of fem_couette.folders; ``force`` as
    there). ``processes``: chains in that many spawned processes (only with a one-process ``comm``).
    ``warm=False``: every case from rest. ``log``: called with one progress line per case (on rank 0). Each
    row holds ``index``, ``values`` ({key: value}) and ROW_KEYS (``case_dir`` relative to OUT). Raises
    SceneError on bad input before anything is solved or written, and Interrupted (a KeyboardInterrupt) on
    Ctrl-C or SIGTERM, after rewriting the tables from the store."""
    if not isinstance(processes, int) or isinstance(processes, bool) or processes < 1:
        raise SceneError(f"--processes {processes!r}: must be a positive integer")
    if processes > 1 and comm.size > 1:
        raise SceneError(f"--processes {processes} under mpiexec -n {comm.size}: use one or the other")
    cases = plan(scene, vary, warm, processes)
    processes = min(processes, len(cases))
    with folders.result_folder(out, comm, force=force, names=folders.OUTPUTS["sweep"]) as folder:
        out = folder.path
        if comm.rank == 0:
            folder.adopt("cases/")
            (out / "cases").mkdir(exist_ok=True)
            folders.remove_leftovers(out / "cases")  # the lock is held and no worker runs yet
        comm.barrier()
        tables = Tables(folder, scene, vary, cases, warm, processes) if comm.rank == 0 else None
        report = Progress(len(cases), log if comm.rank == 0 else None, tables)
        try:
            if processes == 1:
                rows = run_chain(cases, out, comm, report)
            else:
                rows = run_processes([[cases[i] for i in r] for r in chunks(len(cases), processes)], out, report)
        except KeyboardInterrupt as err:
            with interrupt_deferred():  # a second Ctrl-C must not cut the tables short
                stored = stored_rows(cases, out, comm)
                if comm.rank == 0:
                    tables.write(stored)
            raise Interrupted(len(stored), len(cases), out, signal_number(err)) from None
        if comm.rank == 0:
            tables.write(rows)
    return rows


__all__ = ["FIELD_FILES", "ROW_KEYS", "TABLE_FILES", "Case", "Interrupted", "case_key", "chunks", "duration",
           "parse_values", "parse_vary", "plan", "run"]
