"""--processes N: the chains in N spawned processes (MPI.COMM_SELF each), their rows sent back to the parent,
which reports them and, on Ctrl-C, SIGTERM or an error, stops every worker."""

from __future__ import annotations

import multiprocessing
import queue as _queue
from pathlib import Path

from fem_couette._backend import MPI
from fem_couette.interrupts import handle_termination
from fem_couette.studies.sweep.chain import run_chain
from fem_couette.studies.sweep.plan import Case, case_key
from fem_couette.studies.sweep.store import make_record, make_row


def worker(number: int, cases: list[Case], out: str, messages) -> None:
    """One chain in a spawned process (MPI.COMM_SELF); reports each row to the parent through ``messages``."""

    handle_termination()  # SIGTERM from the parent unwinds like Ctrl-C: a staged case folder is removed
    parent = multiprocessing.parent_process()

    def report(row, solved):
        messages.put(("case", number, (row, solved)))
        if parent is not None and not parent.is_alive():  # the sweep was killed: stop after a whole case
            raise SystemExit(1)

    try:
        run_chain(cases, Path(out), MPI.COMM_SELF, report)
        messages.put(("done", number, None))
    except KeyboardInterrupt:
        pass  # Ctrl-C reaches every process of the group, SIGTERM comes from the parent: it handles both
    except BaseException as err:  # noqa: BLE001 - hand it to the parent
        try:
            messages.put(("error", number, err))
        except Exception:  # noqa: BLE001 - an exception that does not pickle
            messages.put(("error", number, RuntimeError(f"{type(err).__name__}: {err}")))


def run_processes(parts: list[list[Case]], out: Path, report) -> list[dict]:
    """Each part as a chain in a spawned process; the rows in sweep order. Ctrl-C, SIGTERM or an
    error stops every worker (SIGTERM, then kill) before it is raised here."""

    context = multiprocessing.get_context("spawn")
    messages = context.Queue()
    workers = [context.Process(target=worker, args=(n, part, str(out), messages), name=f"fem-couette sweep {n}")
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
                                    rows[case.index] = make_row(case, make_record(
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
