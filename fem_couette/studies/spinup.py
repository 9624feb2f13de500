"""A spin-up run into an output folder: the time series staged while the run goes, the final fields, the
history and results.json committed at its end (fem_couette.output.folders)."""

from __future__ import annotations

from fem_couette._backend import MPI
from fem_couette.output import files, folders
from fem_couette.solvers import transient


def run(scene, out, comm=MPI.COMM_WORLD, log=None, force: bool = False) -> transient.SpinupResult:
    """Integrate ``scene`` from rest (solvers.transient.spinup) and write DIR/spinup.xdmf, history.csv,
    solution.xdmf, omega.png and results.json; ``out``: a path or an open folders.OutputFolder."""
    with folders.result_folder(out, comm, force=force, names=folders.OUTPUTS["spinup"]) as folder:
        stage = folder.stage()
        result = transient.spinup(scene, comm, log, series=lambda mesh: files.FieldSeries(stage / "spinup.xdmf",
                                                                                          mesh))
        files.write_spinup(result, stage)
        folder.commit(stage, "results.json")
    return result
