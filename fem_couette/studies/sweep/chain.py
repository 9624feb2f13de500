"""One warm-start chain of cases, solved in order, each from its neighbour's field, each stored as it
finishes; and the rows of what a chain has stored (an interrupted sweep's tables)."""

from __future__ import annotations

import sys
import time
import traceback
from collections import Counter
from pathlib import Path

from fem_couette._backend import MPI
from fem_couette.errors import ConvergenceError
from fem_couette.interrupts import checkpoint, interrupt_deferred
from fem_couette.output.files import load_field
from fem_couette.studies.error_bars import solve_with_error_bars
from fem_couette.studies.sweep.plan import Case, case_key
from fem_couette.studies.sweep.store import make_record, make_row, store_case, stored_record


def solve_case(case: Case, key: str, start: str | None, source, comm) -> tuple[dict, object, bool]:
    """Solve one case. Returns (record, solution or None, whether to store it): a Newton failure is stored
    with its diagnosis; any other error becomes a row only (it may not recur)."""
    t0 = time.perf_counter()
    try:
        sol = solve_with_error_bars(case.scene, comm, initial=source)
    except ConvergenceError as err:
        wall = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
        return make_record(case.scene, key, start, wall=wall, diagnosis=" ".join(str(err).splitlines())), None, True
    except Exception as err:  # noqa: BLE001 - a sweep reports every failure as a row, whatever it is
        if comm.size > 1:  # possibly on some ranks only, the others waiting in a collective: end the run
            print(f"fem-couette: error: rank {comm.rank}: case {case.index}: {type(err).__name__}: {err}\n"
                  f"{traceback.format_exc()}", file=sys.stderr, flush=True)
            comm.Abort(1)
        text = f"{type(err).__name__}: {err} | {traceback.format_exc(limit=3)}"
        return make_record(case.scene, key, start, wall=time.perf_counter() - t0,
                       diagnosis=" ".join(text.splitlines())), None, False
    wall = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    return make_record(case.scene, key, start, sol, wall), sol, True


def _start(case: Case, found: dict) -> str | None:
    """The key of the stored neighbour that ``case`` starts from, or None (from rest): none where the
    neighbour did not converge, or where the chain has gone cold (``_gone_cold``)."""
    p = case.previous
    if p is None or p not in found:
        return None
    key, converged, cold = found[p]
    return key if converged and not cold else None


def _gone_cold(case: Case, record: dict, found: dict) -> bool:
    """Whether the rest of the chain after ``case`` starts from rest: after a non-local case whose warm start
    failed (its record's warm_fallback: the path from rest ran after it), and after every case that was
    solved from rest for that reason. Measured (benchmarks/nonlocal_warm_starts.md): a non-local warm start
    across a change of mesh (H, the drive, the cell sizes) failed in 6 of 6 cases, and its failed steps came on
    top of the path from rest, so that each later case of such a chain would pay them again. Read from the
    records, so that a resumed sweep goes cold where the uninterrupted one did."""
    p = case.previous
    inherited = p is not None and p in found and found[p][2]
    return inherited or (case.scene.material.rheology == "nonlocal" and bool(record.get("warm_fallback")))


def run_chain(cases: list[Case], out: Path, comm, report) -> list[dict]:
    """Run the cases in order, each from its neighbour's field where it has one (``_start``); report(row,
    solved) after each. Keeps in memory only the fields that a later case of the chain still starts from."""
    needed = Counter(c.previous for c in cases if c.previous is not None)
    fields, found, rows = {}, {}, []  # found: index -> (key, converged, gone cold)
    for case in cases:
        p = case.previous
        start = _start(case, found)
        key = case_key(case.scene, start)
        record = stored_record(out, key, comm)
        sol, solved, keep = None, False, True
        if record is None:
            source = None
            if start is not None:
                source = fields.get(p)
                if source is None:
                    source = load_field(out / "cases" / start / "omega.npz", comm)
                if source is None:  # the neighbour's field is gone: from rest, under the cold key
                    start = None
                    key = case_key(case.scene, None)
                    record = stored_record(out, key, comm)
            if record is None:
                record, sol, keep = solve_case(case, key, start, source, comm)
                solved = True
        with interrupt_deferred():  # a stored case is always reported: Ctrl-C lands after both
            if solved and keep:
                store_case(out, record, sol, comm)
            row = make_row(case, record, keep)
            rows.append(row)
            report(row, solved)
        checkpoint(comm)  # under mpiexec: a Ctrl-C between cases, on every rank together
        found[case.index] = (key, bool(record["converged"]), _gone_cold(case, record, found))
        if needed[case.index] and sol is not None and sol.converged:
            # a non-local Solution carries its fluidity too: the neighbour then starts from both (steady.solve)
            fields[case.index] = sol if sol.fields else sol.omega
        if p is not None:
            needed[p] -= 1
            if needed[p] <= 0:
                fields.pop(p, None)
        del sol
    return rows


def stored_rows(cases: list[Case], out: Path, comm) -> list[dict]:
    """The rows of the cases found in the store, walking each chain as run_chain does, without solving."""
    found, rows = {}, []
    for case in cases:
        start = _start(case, found)
        record = stored_record(out, case_key(case.scene, start), comm)
        if record is None and start is not None and not (out / "cases" / start / "omega.npz").exists():
            record = stored_record(out, case_key(case.scene, None), comm)
        if record is not None:
            found[case.index] = (record["key"], bool(record["converged"]), _gone_cold(case, record, found))
            rows.append(make_row(case, record))
    return rows
