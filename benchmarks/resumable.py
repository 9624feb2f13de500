"""What the resumable studies of benchmarks/ share: one JSON per case in a folder, written atomically as soon as
the case is done, so that a rerun solves only the cases that are missing (nonlocal_study.py, error_estimates.py)."""

from __future__ import annotations

import json
import multiprocessing
import time
from collections.abc import Callable
from pathlib import Path


def missing(specs: list[dict], folder: Path) -> list[dict]:
    """The specs whose FOLDER/NAME.json is not there yet."""
    return [s for s in specs if not (folder / f"{s['name']}.json").exists()]


def load(specs: list[dict], folder: Path) -> list[dict]:
    """The stored rows of ``specs``, in their order (the missing ones left out)."""
    return [json.loads(p.read_text()) for s in specs if (p := folder / f"{s['name']}.json").exists()]


def savefig(path: Path, draw: Callable, size: tuple[float, float] = (6, 4)) -> None:
    """draw(ax) on a matplotlib figure (Agg) saved at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=size)
    draw(ax)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def store(folder: Path, name: str, solve: Callable[[], dict]) -> tuple[dict, float]:
    """FOLDER/NAME.json from solve() (written atomically, fem-couette's own writer); the row and its time."""
    from fem_couette.output.folders import json_text, write_atomic

    t0 = time.perf_counter()
    row = solve()
    write_atomic(folder / f"{name}.json", json_text(row))
    return row, time.perf_counter() - t0


def run(todo: list[dict], worker: Callable[[dict], str], processes: int, what: str = "cases") -> None:
    """worker(spec) for each spec, in ``processes`` spawned processes (worker must be a module-level function),
    printing each one's line as it ends."""
    print(f"{len(todo)} {what} to solve", flush=True)
    if processes > 1:
        with multiprocessing.get_context("spawn").Pool(processes) as pool:
            for line in pool.imap_unordered(worker, todo):
                print(line, flush=True)
    else:
        for spec in todo:
            print(worker(spec), flush=True)


def main(specs: Callable[[], list[dict]], folder: Path, worker: Callable[[dict], str], report: Callable[[], None],
         argv: list[str]) -> None:
    """The command line of a study solved in one process, case after case (its times are compared): with
    --report in ``argv`` only report() from the stored cases, else worker(spec) for each missing one of
    specs(), then report()."""
    if "--report" not in argv:
        folder.mkdir(exist_ok=True)
        run(missing(specs(), folder), worker, processes=1)
    report()


def single(path: Path, measure: Callable[[], dict], report: Callable[[dict], None], argv: list[str]) -> None:
    """The command line of a benchmark stored as one JSON at ``path``: measure() written there (atomically,
    fem-couette's own writer), then report(data) of it; with --report in ``argv`` only the report of the
    stored data."""
    from fem_couette.output.folders import write_json

    if "--report" not in argv:
        write_json(path, measure())
    report(json.loads(path.read_text()))
