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
case from rest. A neighbour that did not converge gives no start: the next case starts from rest.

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

import copy
import csv
import hashlib
import io as _io
import itertools
import json
import math
import multiprocessing
import queue as _queue
import sys
import time
import traceback
import xml.etree.ElementTree as ET
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import basix.ufl
import numpy as np
from scipy.spatial import cKDTree

from fem_couette._backend import MPI, dolfinx, ufl
from fem_couette.errors import ConvergenceError
from fem_couette.interrupts import checkpoint, handle_termination, interrupt_deferred, signal_number
from fem_couette.model.scene import Scene, SceneError, _fmt, replace
from fem_couette.output import files as io
from fem_couette.output import folders
from fem_couette.solvers import steady

UNITS = {"R_s": ("geometry", "disc_radius"), "d": ("material", "grain_diameter")}
MAX_VALUES = 100_000  # values of one --vary
DIGITS = 12  # significant digits of generated values: 0.39 + 3 * 0.01 is 0.42, the same up and down

# The columns of sweep.csv, after "index" and the swept keys; sweep.json's rows carry them with "values".
ROW_KEYS = ("height_ratio", "converged", "warm", "newton_iterations", "wall_s", "precession", "regime",
            "surface_centre", "surface_width", "axis_centre", "axis_width", "torque", "torque_normalised",
            "torque_boundary", "omega_top", "dofs", "stages", "warm_fallback", "final_reason", "key", "from",
            "case_dir", "diagnosis")
FIELD_FILES = ("solution.xdmf", "solution.h5", "results.json", "omega.npz", "case.json")


class Interrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM (``signum``) during a sweep: ``stored`` of ``total`` cases are in OUT/cases and in
    the tables."""

    def __init__(self, stored: int, total: int, out: Path, signum: int = 2):
        super().__init__(stored, total, out, signum)
        self.stored, self.total, self.out, self.signum = stored, total, out, signum

    def __str__(self) -> str:
        return (f"interrupted: {self.stored} of {self.total} cases are stored in {self.out / 'cases'} and listed "
                f"in {self.out / 'sweep.csv'}; run the same sweep again to resume")


# ------------------------------------------------------------------------------------------------ values


def _round(value: float, scale: float) -> float:
    """``value`` to DIGITS significant digits of ``scale``: range values become the decimals they stand for."""
    if value == 0 or not math.isfinite(value):
        return value
    digits = DIGITS - 1 - math.floor(math.log10(abs(scale or value)))
    return float(round(value, digits)) + 0.0  # + 0.0: no -0.0


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SceneError(f"{what}: {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise SceneError(f"{what}: {text.strip()!r} is not finite")
    return value


def parse_values(text: str, what: str = "values") -> list[float]:
    """``"a:b:step"`` -> [a, a + step, ..., b] (b included within round-off; step < 0 runs downwards),
    ``"a,b,c"`` -> as listed, ``"a"`` -> [a]. ``what`` names the option in the error messages."""
    body = text.strip()
    if not body:
        raise SceneError(f"{what}: no values (expected a:b:step or a,b,c)")
    if ":" in body:
        parts = body.split(":")
        if len(parts) != 3:
            raise SceneError(f"{what}: {body!r}: expected start:stop:step, e.g. 0.39:0.84:0.01")
        a, b, step = (_number(p, what) for p in parts)
        if step == 0:
            raise SceneError(f"{what}: {body!r}: the step must not be 0")
        span = (b - a) / step
        if span < -1e-9:
            raise SceneError(f"{what}: {body!r}: a step of {_fmt(step)} never reaches {_fmt(b)} from {_fmt(a)} "
                             f"(use {_fmt(-step)} to sweep the other way)")
        count = math.floor(span + 1e-9) + 1
        if count > MAX_VALUES:
            raise SceneError(f"{what}: {body!r}: {count} values, more than {MAX_VALUES}")
        scale = max(abs(a), abs(b), abs(step))
        return [_round(a + i * step, scale) for i in range(count)]
    items = body.split(",")
    if any(not item.strip() for item in items):
        raise SceneError(f"{what}: {body!r}: an empty item in the list")
    return [_number(item, what) for item in items]


def _default_value(scene: Scene, key: str, what: str):
    data = scene.to_dict()
    section, _, name = key.partition(".")
    if section not in data or not isinstance(data[section], dict):
        sections = ", ".join(k for k, v in data.items() if isinstance(v, dict))
        raise SceneError(f"{what}: unknown key {key!r} (sections: {sections})")
    if name not in data[section]:
        raise SceneError(f"{what}: unknown key {key!r} (known in {section}: {', '.join(sorted(data[section]))})")
    value = data[section][name]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SceneError(f"{what}: {key} = {_fmt(value)} is not a number and cannot be swept")
    return value


def parse_vary(text: str, scene: Scene) -> tuple[str, list[float]]:
    """``"geometry.fill_height=0.39:0.84:0.01*R_s"`` -> ("geometry.fill_height", [0.0351, ..., 0.0756]).

    Units: ``*R_s`` multiplies by geometry.disc_radius of ``scene``, ``*d`` by material.grain_diameter; the
    products are rounded to 12 significant digits. Integer keys (solver.degree, ...) take integral values.
    Raises SceneError naming the key or the value. The values of each case are checked against the whole
    scene by :func:`plan` (and :func:`run`) before anything is solved."""
    what = f"--vary {text.strip()}"
    if "=" not in text:
        raise SceneError(f"{what}: expected KEY=VALUES, e.g. geometry.fill_height=0.39:0.84:0.01*R_s")
    key, spec = (t.strip() for t in text.split("=", 1))
    default = _default_value(scene, key, what)
    factor = 1.0
    if "*" in spec:
        spec, unit = (t.strip() for t in spec.rsplit("*", 1))
        if unit not in UNITS:
            raise SceneError(f"{what}: unknown unit {unit!r} (known: {', '.join('*' + u for u in UNITS)})")
        section, name = UNITS[unit]
        factor = getattr(getattr(scene, section), name)
    values = parse_values(spec, what)
    if factor != 1.0:
        values = [_round(v * factor, v * factor) for v in values]
    if isinstance(default, int):
        if any(v != int(v) for v in values):
            raise SceneError(f"{what}: {key} takes integers, got {', '.join(_fmt(v) for v in values if v != int(v))}")
        return key, [int(v) for v in values]
    return key, values


# -------------------------------------------------------------------------------------------------- plan


@dataclass
class Case:
    """One case of a sweep: its position, its swept values, its resolved scene, and the index of the case
    whose field starts it (None: from rest)."""

    index: int
    values: dict
    scene: Scene
    previous: int | None


def _neighbour(position: tuple[int, ...], shape: tuple[int, ...]) -> int | None:
    """Flat index of the chain neighbour of a grid position: one step back along the last axis whose index
    is non-zero with all later axes at 0 (the previous value of the last key; a row's first case continues
    from the previous row's first case)."""
    for axis in reversed(range(len(shape))):
        if position[axis] > 0:
            previous = list(position)
            previous[axis] -= 1
            return int(np.ravel_multi_index(previous, shape))
    return None


def chunks(total: int, processes: int) -> list[range]:
    """The case indices split into ``processes`` contiguous, nearly equal chunks (the first ones longer)."""
    processes = max(1, min(processes, total))
    size, extra = divmod(total, processes)
    bounds = [0]
    for n in range(processes):
        bounds.append(bounds[-1] + size + (n < extra))
    return [range(a, b) for a, b in zip(bounds[:-1], bounds[1:])]


def plan(scene: Scene, vary: list[tuple[str, list]], warm: bool = True, processes: int = 1) -> list[Case]:
    """The cases of a sweep in sweep order (the last key fastest), each scene validated (SceneError naming
    the case, the key and the value), with their warm-start neighbours within each process's chunk."""
    if not vary:
        raise SceneError("--vary: nothing to sweep (give at least one --vary KEY=VALUES)")
    keys = [key for key, _ in vary]
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    if repeated:
        raise SceneError(f"--vary {repeated[0]}: given more than once")
    for key, values in vary:
        if not values:
            raise SceneError(f"--vary {key}: no values")
    shape = tuple(len(values) for _, values in vary)
    total = math.prod(shape)
    if total > MAX_VALUES:
        raise SceneError(f"--vary: {' x '.join(map(str, shape))} = {total} cases, more than {MAX_VALUES}")
    start_of = {}
    for r in chunks(total, processes):
        for i in r:
            start_of[i] = r.start
    cases = []
    for index, position in enumerate(itertools.product(*(range(n) for n in shape))):
        values = {key: vary[axis][1][i] for axis, (key, i) in enumerate(zip(keys, position))}
        try:
            case_scene = replace(scene, **values)
        except SceneError as err:
            shown = ", ".join(f"{k} = {_fmt(v)}" for k, v in values.items())
            raise SceneError(f"--vary: case {index} ({shown}): {err}") from None
        previous = _neighbour(position, shape) if warm else None
        if previous is not None and previous < start_of[index]:
            previous = None  # the neighbour belongs to another process's chain
        cases.append(Case(index, values, case_scene, previous))
    return cases


def case_key(scene: Scene, start: str | None) -> str:
    """16 hex digits of SHA-256 of the resolved scene and of the start ("cold", or "warm from KEY")."""
    text = json.dumps({"scene": scene.to_dict(), "start": "cold" if start is None else f"warm from {start}"},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# -------------------------------------------------------------------------------------------- one case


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


def _record(scene: Scene, key: str, start: str | None, sol=None, wall: float = math.nan,
            diagnosis: str | None = None) -> dict:
    """case.json: everything of a case that does not depend on the sweep it is part of."""
    g = scene.geometry
    record = {"key": key, "warm": start is not None, "from": start, "height_ratio": g.fill_height / g.disc_radius,
              "converged": False, "newton_iterations": None, "wall_s": wall, "diagnosis": diagnosis}
    if sol is not None:
        q, stages = sol.qoi, sol.continuation.stages
        target = scene.physics.regularisation_size * abs(scene.drive.disc_angular_velocity)
        surface, axis, torque = q["surface_band"] or {}, q["axis_band"] or {}, q["torque"]
        record.update(
            converged=sol.converged, newton_iterations=sol.continuation.iterations,
            precession=q["precession"], regime=q["regime"], omega_top=q["omega_top"],
            surface_centre=surface.get("centre/R_s"), surface_width=surface.get("width/R_s"),
            axis_centre=axis.get("centre/R_s"), axis_width=axis.get("width/R_s"),
            torque=torque["reaction"], torque_normalised=torque["reaction/(2 pi mu_s P_bottom R_s^3)"],
            torque_boundary=torque["boundary"], dofs=sol.dofs, stages=len(stages),
            warm_fallback=start is not None and any(s.eps > target * (1 + 1e-9) for s in stages),
            final_reason=stages[-1].reason if stages else None)
    record["scene"] = scene.to_dict()
    return _plain(record)


def _row(case: Case, record: dict, stored: bool = True) -> dict:
    """A row of the tables: the case's index and swept values, and its record (case_dir relative to OUT,
    None for a failure that was not stored)."""
    row = {"index": case.index, "values": dict(case.values)}
    row.update({k: record.get(k) for k in ROW_KEYS})
    row["case_dir"] = f"cases/{record['key']}" if stored else None
    return row


def _solve(case: Case, key: str, start: str | None, source, comm) -> tuple[dict, object, bool]:
    """Solve one case. Returns (record, solution or None, whether to store it): a Newton failure is stored
    with its diagnosis; any other error becomes a row only (it may not recur)."""
    t0 = time.perf_counter()
    try:
        sol = steady.solve(case.scene, comm, initial=source)
    except ConvergenceError as err:
        wall = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
        return _record(case.scene, key, start, wall=wall, diagnosis=" ".join(str(err).splitlines())), None, True
    except Exception as err:  # noqa: BLE001 - a sweep reports every failure as a row, whatever it is
        if comm.size > 1:  # possibly on some ranks only, the others waiting in a collective: end the run
            print(f"fem-couette: error: rank {comm.rank}: case {case.index}: {type(err).__name__}: {err}\n"
                  f"{traceback.format_exc()}", file=sys.stderr, flush=True)
            comm.Abort(1)
        text = f"{type(err).__name__}: {err} | {traceback.format_exc(limit=3)}"
        return _record(case.scene, key, start, wall=time.perf_counter() - t0,
                       diagnosis=" ".join(text.splitlines())), None, False
    wall = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    return _record(case.scene, key, start, sol, wall), sol, True


def _save_field(sol, path: Path) -> None:
    """omega.npz: the P1 mesh (points, cells) and Omega at its dofs (dof_points, omega, degree), gathered on
    rank 0 (collective). Enough to rebuild the exact field on any number of processes."""

    omega = sol.omega
    V = omega.function_space
    mesh = V.mesh
    owned = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
    n_cells = mesh.topology.index_map(mesh.topology.dim).size_local
    nodes = dolfinx.mesh.entities_to_geometry(mesh, mesh.topology.dim, np.arange(n_cells, dtype=np.int32))
    local = (V.tabulate_dof_coordinates()[:owned, :2], omega.x.array[:owned].copy(),
             mesh.geometry.input_global_indices[nodes], mesh.geometry.x[nodes][:, :, :2])
    gathered = mesh.comm.gather(local, root=0)
    if mesh.comm.rank != 0:
        return
    dof_points, values, ids, x = (np.concatenate([g[k] for g in gathered]) for k in range(4))
    _, first, inverse = np.unique(ids.ravel(), return_index=True, return_inverse=True)
    np.savez(path, degree=sol.scene.solver.degree, points=x.reshape(-1, 2)[first],
             cells=inverse.reshape(ids.shape).astype(np.int64), dof_points=dof_points, omega=values)


def _load_field(path: Path, comm):
    """The Omega saved by _save_field, rebuilt on ``comm`` (collective); None if it cannot be read."""
    data = None
    if comm.rank == 0:
        try:
            with np.load(path) as f:
                data = {k: f[k] for k in ("degree", "points", "cells", "dof_points", "omega")}
            if data["cells"].ndim != 2 or data["cells"].shape[1] != 3:
                data = None
        except (OSError, ValueError, KeyError):
            data = None
    data = comm.bcast(data, root=0)
    if data is None:
        return None


    element = ufl.Mesh(basix.ufl.element("Lagrange", "triangle", 1, shape=(2,)))
    cells = data["cells"] if comm.rank == 0 else np.empty((0, 3), dtype=np.int64)
    points = data["points"] if comm.rank == 0 else np.empty((0, 2))
    mesh = dolfinx.mesh.create_mesh(comm, cells, element, points)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", int(data["degree"])))
    field = dolfinx.fem.Function(V, name="Omega")
    distance, nearest = cKDTree(data["dof_points"]).query(V.tabulate_dof_coordinates()[:, :2])
    scale = float(np.abs(data["points"]).max())
    if not comm.allreduce(bool(distance.max(initial=0.0) <= 1e-9 * scale), op=MPI.LAND):
        return None
    field.x.array[:] = data["omega"][nearest]
    return field


def _store(out: Path, record: dict, sol, comm) -> None:
    """OUT/cases/KEY/: the fields, results.json and omega.npz of a solution, and case.json (its row, written
    last: a case is stored when its case.json is). Staged beside it and renamed into place whole, or
    committed file by file into a folder of that key that is already there (folders.place)."""

    cases = out / "cases"
    stage = comm.bcast(folders.new_stage(cases) if comm.rank == 0 else None, root=0)
    try:
        if sol is not None:
            io.write_fields(sol, stage / "solution.xdmf")
            _save_field(sol, stage / "omega.npz")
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


def _stored(out: Path, key: str, comm) -> dict | None:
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


def _chain(cases: list[Case], out: Path, comm, report) -> list[dict]:
    """Run the cases in order, each from its neighbour's field where it has one; report(row, solved) after
    each. Keeps in memory only the fields that a later case of the chain still starts from."""
    needed = Counter(c.previous for c in cases if c.previous is not None)
    fields, found, rows = {}, {}, []  # found: index -> (key, converged)
    for case in cases:
        p = case.previous
        start = found[p][0] if p is not None and p in found and found[p][1] else None
        key = case_key(case.scene, start)
        record = _stored(out, key, comm)
        sol, solved, keep = None, False, True
        if record is None:
            source = None
            if start is not None:
                source = fields.get(p)
                if source is None:
                    source = _load_field(out / "cases" / start / "omega.npz", comm)
                if source is None:  # the neighbour's field is gone: from rest, under the cold key
                    start = None
                    key = case_key(case.scene, None)
                    record = _stored(out, key, comm)
            if record is None:
                record, sol, keep = _solve(case, key, start, source, comm)
                solved = True
        with interrupt_deferred():  # a stored case is always reported: Ctrl-C lands after both
            if solved and keep:
                _store(out, record, sol, comm)
            row = _row(case, record, keep)
            rows.append(row)
            report(row, solved)
        checkpoint(comm)  # under mpiexec: a Ctrl-C between cases, on every rank together
        found[case.index] = (key, bool(record["converged"]))
        if needed[case.index] and sol is not None and sol.converged:
            fields[case.index] = sol.omega
        if p is not None:
            needed[p] -= 1
            if needed[p] <= 0:
                fields.pop(p, None)
        del sol
    return rows


def _stored_rows(cases: list[Case], out: Path, comm) -> list[dict]:
    """The rows of the cases found in the store, walking each chain as _chain does, without solving."""
    found, rows = {}, []
    for case in cases:
        p = case.previous
        start = found[p][0] if p is not None and p in found and found[p][1] else None
        record = _stored(out, case_key(case.scene, start), comm)
        if record is None and start is not None and not (out / "cases" / start / "omega.npz").exists():
            record = _stored(out, case_key(case.scene, None), comm)
        if record is not None:
            found[case.index] = (record["key"], bool(record["converged"]))
            rows.append(_row(case, record))
    return rows


# ------------------------------------------------------------------------------------------ processes


def _worker(number: int, cases: list[Case], out: str, messages) -> None:
    """One chain in a spawned process (MPI.COMM_SELF); reports each row to the parent through ``messages``."""

    handle_termination()  # SIGTERM from the parent unwinds like Ctrl-C: a staged case folder is removed
    parent = multiprocessing.parent_process()

    def report(row, solved):
        messages.put(("case", number, (row, solved)))
        if parent is not None and not parent.is_alive():  # the sweep was killed: stop after a whole case
            raise SystemExit(1)

    try:
        _chain(cases, Path(out), MPI.COMM_SELF, report)
        messages.put(("done", number, None))
    except KeyboardInterrupt:
        pass  # Ctrl-C reaches every process of the group, SIGTERM comes from the parent: it handles both
    except BaseException as err:  # noqa: BLE001 - hand it to the parent
        try:
            messages.put(("error", number, err))
        except Exception:  # noqa: BLE001 - an exception that does not pickle
            messages.put(("error", number, RuntimeError(f"{type(err).__name__}: {err}")))


def _processes(parts: list[list[Case]], out: Path, report) -> list[dict]:

    context = multiprocessing.get_context("spawn")
    messages = context.Queue()
    workers = [context.Process(target=_worker, args=(n, part, str(out), messages), name=f"fem-couette sweep {n}")
               for n, part in enumerate(parts)]
    rows, pending, dead = {}, set(range(len(workers))), {}
    try:
        for w in workers:
            w.start()
        while pending:
            try:
                kind, n, payload = messages.get(timeout=0.5)
            except _queue.Empty:
                for n in sorted(pending):
                    if not workers[n].is_alive():
                        if n in dead:  # dead for a whole timeout with nothing left to read
                            pending.discard(n)
                            for case in parts[n]:
                                if case.index not in rows:
                                    rows[case.index] = _row(case, _record(
                                        case.scene, case_key(case.scene, None), None,
                                        diagnosis=f"not run: sweep process {n} exited with code "
                                                  f"{workers[n].exitcode}"), stored=False)
                                    report(rows[case.index], False)
                        dead[n] = True
                continue
            if kind == "case":
                row, solved = payload
                rows[row["index"]] = row
                report(row, solved)
            elif kind == "done":
                pending.discard(n)
            else:
                raise payload
    finally:
        started = [w for w in workers if w.pid is not None]
        for w in started:
            if w.is_alive():
                w.terminate()
        for w in started:
            w.join(timeout=30)
            if w.is_alive():
                w.kill()
                w.join()
    return [rows[i] for i in sorted(rows)]


# ------------------------------------------------------------------------------------------------ output


def _csv_text(rows: list[dict], swept: list[str]) -> str:
    buffer = _io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["index", *swept, *ROW_KEYS])
    for row in rows:
        cells = [row["index"], *(row["values"].get(k) for k in swept), *(row.get(k) for k in ROW_KEYS)]
        writer.writerow(["" if c is None else repr(c) if isinstance(c, float) else c for c in cells])
    return buffer.getvalue()


class _Series:
    """sweep.xdmf: a temporal collection with one grid per converged case (time = case index) whose data
    items point into cases/KEY/solution.h5; each case's grid is read once from its own solution.xdmf."""

    def __init__(self, out: Path):
        self.out = out
        self.grids: dict[str, ET.Element | None] = {}

    def _grid(self, case_dir: str) -> ET.Element | None:
        if case_dir not in self.grids:
            try:
                domain = ET.parse(self.out / case_dir / "solution.xdmf").getroot().find("Domain")
            except (OSError, ET.ParseError):
                domain = None
            mesh = domain.find("Grid[@Name='mesh']") if domain is not None else None
            if mesh is None:
                self.grids[case_dir] = None
                return None
            grid = ET.Element("Grid", Name="case", GridType="Uniform")
            grid.extend(copy.deepcopy(mesh.find(tag)) for tag in ("Topology", "Geometry"))
            for collection in domain.findall("Grid[@CollectionType='Temporal']"):
                attribute = collection.find("Grid/Attribute")
                if attribute is not None:
                    grid.append(copy.deepcopy(attribute))
            for item in grid.iter("DataItem"):
                item.text = f"{case_dir}/{item.text.strip()}"
            self.grids[case_dir] = grid
        return self.grids[case_dir]

    def text(self, rows: list[dict]) -> str:
        root = ET.Element("Xdmf", Version="3.0")
        series = ET.SubElement(ET.SubElement(root, "Domain"), "Grid", Name="sweep", GridType="Collection",
                               CollectionType="Temporal")
        for row in rows:
            grid = self._grid(row["case_dir"]) if row["converged"] else None
            if grid is None:
                continue
            grid = copy.deepcopy(grid)
            grid.set("Name", f"case {row['index']}")
            grid.insert(2, ET.Element("Time", Value=str(row["index"])))
            series.append(grid)
        ET.indent(root)
        return '<?xml version="1.0"?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n' + ET.tostring(root, "unicode") + "\n"


class _Tables:
    """OUT/sweep.csv, sweep.json and sweep.xdmf, rewritten (atomically) whenever a row arrives."""

    def __init__(self, folder: folders.OutputFolder, scene: Scene, vary, cases: list[Case], warm: bool,
                 processes: int):
        self.folder, self.out = folder, folder.path
        self.scene, self.vary, self.total = scene, vary, len(cases)
        self.warm, self.processes = warm, processes
        self.rows: dict[int, dict] = {}
        self.series = _Series(self.out)

    def add(self, row: dict) -> None:
        self.rows[row["index"]] = row
        self.write()

    def write(self, rows: list[dict] | None = None) -> None:
        """The three tables, committed together with sweep.json last (folders.commit), so that a sweep.json
        on disk always describes the sweep.csv and sweep.xdmf beside it."""
        if rows is not None:
            self.rows = {row["index"]: row for row in rows}
        ordered = [self.rows[i] for i in sorted(self.rows)]
        swept = [key for key, _ in self.vary]
        stage = self.folder.stage(collective=False)
        (stage / "sweep.csv").write_text(_csv_text(ordered, swept))
        (stage / "sweep.xdmf").write_text(self.series.text(ordered))
        folders.write_json(stage / "sweep.json", {
            "scene": self.scene.to_dict(), "vary": [[k, list(v)] for k, v in self.vary], "warm": self.warm,
            "processes": self.processes, "cases": self.total, "complete": len(ordered) == self.total,
            "rows": ordered, "files": folders.describe(stage, ("sweep.csv", "sweep.xdmf"))})
        self.folder.commit(stage, "sweep.json", collective=False)


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


def _value_text(value) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


class _Progress:
    """One line per finished case: a bar, index/total, the swept values, Newton iterations, time, ETA."""

    def __init__(self, total: int, log, tables: _Tables | None):
        self.total, self.log, self.tables = total, log, tables
        self.done = self.solved = 0
        self.t0 = time.perf_counter()
        self.solved_rows: list[dict] = []

    def __call__(self, row: dict, solved: bool) -> None:
        self.done += 1
        if solved:
            self.solved += 1
            self.solved_rows.append(row)
        if self.tables is not None:
            self.tables.add(row)
        if self.log is None:
            return
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / self.solved * (self.total - self.done) if self.solved else math.nan
        width = 20
        filled = round(width * self.done / self.total)
        values = ", ".join(f"{k}={_value_text(v)}" for k, v in row["values"].items())
        if row["converged"]:
            status = (f"{row['regime']} omega_p={row['precession']:.4f}, {row['newton_iterations']} Newton its, "
                      f"{row['wall_s']:.1f} s, {'warm' if row['warm'] else 'cold'}")
            if not solved:
                status = f"stored ({status})"
        else:
            status = f"FAILED{' (stored)' if not solved else ''}: {(row['diagnosis'] or '')[:80]}"
        self.log(f"[{'#' * filled}{'.' * (width - filled)}] {self.done:>{len(str(self.total))}}/{self.total} "
                 f"{values} (H/R_s {row['height_ratio']:.4f}): {status} | ETA {_duration(eta)}")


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
        tables = _Tables(folder, scene, vary, cases, warm, processes) if comm.rank == 0 else None
        report = _Progress(len(cases), log if comm.rank == 0 else None, tables)
        try:
            if processes == 1:
                rows = _chain(cases, out, comm, report)
            else:
                rows = _processes([[cases[i] for i in r] for r in chunks(len(cases), processes)], out, report)
        except KeyboardInterrupt as err:
            with interrupt_deferred():  # a second Ctrl-C must not cut the tables short
                stored = _stored_rows(cases, out, comm)
                if comm.rank == 0:
                    tables.write(stored)
            raise Interrupted(len(stored), len(cases), out, signal_number(err)) from None
        if comm.rank == 0:
            tables.write(rows)
    return rows
