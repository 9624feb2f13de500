"""OUT/sweep.csv, sweep.json and sweep.xdmf (a ParaView time series, time = case index), rewritten whole
after every case, and the one-line progress report of each case."""

from __future__ import annotations

import copy
import csv
import io as _io
import math
import time
import xml.etree.ElementTree as ET
from pathlib import Path

from fem_couette.analysis.quantities import UNITS, text
from fem_couette.model.scene import ERROR_BAR_QUANTITIES, Scene, key_unit
from fem_couette.output import folders
from fem_couette.studies.sweep.plan import Case
from fem_couette.studies.sweep.store import ROW_KEYS

ROW_UNITS = {**UNITS, **{f"{name}_error": UNITS[name] for name in ERROR_BAR_QUANTITIES},
             "wall_s": "s"}  # the other columns are counts, flags and names


def csv_text(rows: list[dict], swept: list[str]) -> str:
    """sweep.csv: a header, then the unit of each column ("" for counts, flags and names: read the table
    with pandas.read_csv(path, skiprows=[1])), then one row per case."""
    buffer = _io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["index", *swept, *ROW_KEYS])
    writer.writerow(["unit", *(key_unit(k) for k in swept), *(ROW_UNITS.get(k, "") for k in ROW_KEYS)])
    for row in rows:
        cells = [row["index"], *(row["values"].get(k) for k in swept), *(row.get(k) for k in ROW_KEYS)]
        writer.writerow(["" if c is None else repr(c) if isinstance(c, float) else c for c in cells])
    return buffer.getvalue()


class Series:
    """sweep.xdmf: a temporal collection with one grid per converged case (time = case index) whose data
    items point into cases/KEY/solution.h5; each case's grid "solution" is read once from its own solution.xdmf."""

    def __init__(self, out: Path):
        self.out = out
        self.grids: dict[str, ET.Element | None] = {}

    def _grid(self, case_dir: str) -> ET.Element | None:
        if case_dir not in self.grids:
            try:
                domain = ET.parse(self.out / case_dir / "solution.xdmf").getroot().find("Domain")
            except (OSError, ET.ParseError):
                domain = None
            solution = domain.find("Grid[@Name='solution']") if domain is not None else None
            if solution is None:
                self.grids[case_dir] = None
                return None
            grid = ET.Element("Grid", Name="case", GridType="Uniform")
            grid.extend(copy.deepcopy(solution.find(tag)) for tag in ("Topology", "Geometry"))
            grid.extend(copy.deepcopy(a) for a in solution.findall("Attribute"))
            for item in grid.iter("DataItem"):
                item.text = f"{case_dir}/{item.text.strip()}"
            self.grids[case_dir] = grid
        return self.grids[case_dir]

    def text(self, rows: list[dict]) -> str:
        """sweep.xdmf for ``rows``: one grid per converged case, time = case index."""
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


class Tables:
    """OUT/sweep.csv, sweep.json and sweep.xdmf, rewritten (atomically) whenever a row arrives."""

    def __init__(self, folder: folders.OutputFolder, scene: Scene, vary, cases: list[Case], warm: bool,
                 processes: int):
        self.folder, self.out = folder, folder.path
        self.scene, self.vary, self.total = scene, vary, len(cases)
        self.warm, self.processes = warm, processes
        self.rows: dict[int, dict] = {}
        self.series = Series(self.out)

    def add(self, row: dict) -> None:
        """A finished case: the tables rewritten with it."""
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
        (stage / "sweep.csv").write_text(csv_text(ordered, swept))
        (stage / "sweep.xdmf").write_text(self.series.text(ordered))
        folders.write_json(stage / "sweep.json", {
            "scene": self.scene.to_dict(), "vary": [[k, list(v)] for k, v in self.vary], "warm": self.warm,
            "processes": self.processes, "cases": self.total, "complete": len(ordered) == self.total,
            "rows": ordered, "files": folders.describe(stage, ("sweep.csv", "sweep.xdmf"))})
        self.folder.commit(stage, "sweep.json", collective=False)


def duration(seconds: float) -> str:
    """Seconds as '12 s', '3 min 05 s' or '1 h 02 min' ('?' if not finite)."""
    if not math.isfinite(seconds):
        return "?"
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


def value_text(value) -> str:
    """A swept value as the progress line shows it."""
    return f"{value:.6g}" if isinstance(value, float) else str(value)


class Progress:
    """One line per finished case: a bar, index/total, the swept values, Newton iterations, time, ETA."""

    def __init__(self, total: int, log, tables: Tables | None):
        self.total, self.log, self.tables = total, log, tables
        self.done = self.solved = 0
        self.t0 = time.perf_counter()
        self.solved_rows: list[dict] = []

    def __call__(self, row: dict, solved: bool) -> None:
        """The progress line of a finished case (``solved``: solved now, not found in the store)."""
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
        values = ", ".join(f"{k}={value_text(v)}" for k, v in row["values"].items())
        if row["converged"]:
            status = (f"{row['regime']} omega_p={text(row['precession'])}, {row['newton_iterations']} Newton its, "
                      f"{row['wall_s']:.1f} s, {'warm' if row['warm'] else 'cold'}")
            if not solved:
                status = f"stored ({status})"
        else:
            status = f"FAILED{' (stored)' if not solved else ''}: {(row['diagnosis'] or '')[:80]}"
        self.log(f"[{'#' * filled}{'.' * (width - filled)}] {self.done:>{len(str(self.total))}}/{self.total} "
                 f"{values} (H/R_s {row['height_ratio']:.4f}): {status} | ETA {duration(eta)}")
