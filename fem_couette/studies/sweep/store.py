"""The store of a sweep, OUT/cases/KEY/: a case's record and row, its fields (omega.npz, from which a
later run restarts the chain), written whole (output.folders.place) and read back."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from fem_couette.model.scene import ERROR_BAR_QUANTITIES, Scene, drive_scale
from fem_couette.output import files as io
from fem_couette.output import folders
from fem_couette.studies.sweep.plan import Case

# The columns of sweep.csv, after "index" and the swept keys; sweep.json's rows carry them with "values".
ERROR_KEYS = tuple(f"{name}_error" for name in ERROR_BAR_QUANTITIES)  # studies.error_bars: each quantity's error
ROW_KEYS = ("height_ratio", "converged", "warm", "newton_iterations", "wall_s", "precession", "regime",
            "surface_centre", "surface_width", "axis_centre", "axis_width", "torque", "torque_normalised",
            "torque_boundary", "omega_top", *ERROR_KEYS, "dofs", "stages", "warm_fallback", "final_reason", "key",
            "from", "case_dir", "diagnosis")


FIELD_FILES = ("solution.xdmf", "solution.h5", "results.json", "omega.npz", "case.json")


def _plain(value):
    """JSON's view of a value (non-finite floats -> None, numpy scalars -> Python), so that a row read back
    from case.json equals the row in memory."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def make_record(scene: Scene, key: str, start: str | None, sol=None, wall: float = math.nan,
            diagnosis: str | None = None) -> dict:
    """case.json: everything of a case that does not depend on the sweep it is part of."""
    g = scene.geometry
    record = {"key": key, "warm": start is not None, "from": start, "height_ratio": g.fill_height / g.disc_radius,
              "converged": False, "newton_iterations": None, "wall_s": wall, "diagnosis": diagnosis}
    if sol is not None:
        stages = sol.continuation.stages
        # eps is relative to the fastest wall (drive_scale), not to the disc: in Fenistein's and the annular
        # cell the disc is at rest, and every stage, the warm start's own too, was above a target of 0
        target = scene.physics.regularisation_size * drive_scale(scene)
        record.update(sol.quantities.row())
        if sol.error_bars is not None:
            record.update({f"{name}_error": getattr(sol.error_bars, name).error for name in ERROR_BAR_QUANTITIES})
        record.update(
            converged=sol.converged, newton_iterations=sol.continuation.iterations, dofs=sol.dofs,
            stages=len(stages),
            warm_fallback=start is not None and any(s.eps > target * (1 + 1e-9) for s in stages),
            final_reason=stages[-1].reason if stages else None)
    record["scene"] = scene.to_dict()
    return _plain(record)


def make_row(case: Case, record: dict, stored: bool = True) -> dict:
    """A row of the tables: the case's index and swept values, and its record (case_dir relative to OUT,
    None for a failure that was not stored)."""
    row = {"index": case.index, "values": dict(case.values)}
    row.update({k: record.get(k) for k in ROW_KEYS})
    row["case_dir"] = f"cases/{record['key']}" if stored else None
    return row


def store_case(out: Path, record: dict, sol, comm) -> None:
    """OUT/cases/KEY/: the fields, results.json and omega.npz of a solution, and case.json (its row, written
    last: a case is stored when its case.json is). Staged beside it and renamed into place whole, or
    committed file by file into a folder of that key that is already there (folders.place)."""

    cases = out / "cases"
    stage = comm.bcast(folders.new_stage(cases) if comm.rank == 0 else None, root=0)
    try:
        if sol is not None:
            io.write_fields(sol, stage / "solution.xdmf")
            io.save_field(sol, stage / "omega.npz")
            if comm.rank == 0:
                result = io.results(sol)
                result["files"] = folders.describe(stage, ("solution.xdmf", "solution.h5"))
                io.write_json(stage / "results.json", result)
        if comm.rank == 0:
            names = [n for n in FIELD_FILES if n != "case.json"]
            io.write_json(stage / "case.json", {**record, "files": folders.describe(stage, names)})
            folders.place(stage, cases / record["key"], "case.json", lambda name: name in FIELD_FILES)
        comm.barrier()
    finally:
        if comm.rank == 0:
            folders.remove_stage(stage)  # gone already when placed


def stored_record(out: Path, key: str, comm) -> dict | None:
    """The record of a stored case, or None (read on rank 0, the same on every rank)."""
    record = None
    if comm.rank == 0:
        try:
            record = json.loads((out / "cases" / key / "case.json").read_text())
        except (OSError, ValueError):
            record = None
        if not isinstance(record, dict) or record.get("key") != key:
            record = None
    return comm.bcast(record, root=0)
