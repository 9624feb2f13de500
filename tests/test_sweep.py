"""Sweeps (fem_couette.sweep, ``fem-couette sweep``) and the Coulomb companion (``fem-couette coulomb``).

Every solve is the coarse P1 scene of conftest (~300 dofs, a fraction of a second each); the reference is one
warm sweep H/R_s = 0.5, 0.55, ..., 0.7 (open to intermediate), solved once per module.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import COARSE, coarse_scene, toml_document

import fem_couette
from fem_couette import cli
from fem_couette._backend import MPI
from fem_couette.model.scene import SceneError
from fem_couette.output import files as io
from fem_couette.output import folders
from fem_couette.studies import coulomb_limit as companion
from fem_couette.studies import sweep
from fem_couette.studies.sweep import chain

ROOT = Path(__file__).resolve().parents[1]
MPIEXEC = Path(sys.executable).parent / "mpiexec"
HEIGHTS = "geometry.fill_height=0.5:0.7:0.05*R_s"
QOIS = ("precession", "surface_centre", "surface_width", "axis_centre", "axis_width", "torque",
        "torque_normalised", "height_ratio", "omega_top")
API_KEYS = {"values", "converged", "warm", "newton_iterations", "wall_s", "precession", "regime", "surface_centre",
            "surface_width", "axis_centre", "axis_width", "torque", "height_ratio", "case_dir"}
FIELDS = ["Omega", "eta", "inertial_number", "mu", "pressure", "strain_rate", "u_theta"]


def _vary(text=HEIGHTS, scene=None):
    scene = scene or coarse_scene()
    return [sweep.parse_vary(text, scene)]


def _scene_file(directory: Path) -> Path:
    """coarse_scene() as a TOML file named scene.toml (the name is part of the case keys)."""
    nested = {}
    for key, value in COARSE.items():
        section, name = key.split(".")
        nested.setdefault(section, {})[name] = value
    path = directory / "scene.toml"
    path.write_text(toml_document(nested))
    assert fem_couette.load_scene(path).to_dict() == coarse_scene().to_dict()
    return path


def _same_qois(rows, reference, rtol):
    assert [r["values"] for r in rows] == [r["values"] for r in reference]
    for row, ref in zip(rows, reference):
        assert row["converged"] and row["regime"] == ref["regime"], (row, ref)
        for key in QOIS:
            if ref[key] is None:
                assert row[key] is None, key
            else:
                assert abs(row[key] - ref[key]) <= rtol * max(abs(ref[key]), 1e-12), (row["index"], key, row[key],
                                                                                   ref[key])


def _complete_cases(out: Path) -> list[str]:
    """The visible case folders, each checked complete (every file of a converged case, a record of its own)."""
    names = sorted(p.name for p in (out / "cases").iterdir())
    for name in names:
        assert not name.startswith("."), f"a partial folder was left behind: {name}"
        record = json.loads((out / "cases" / name / "case.json").read_text())
        assert record["key"] == name and record["converged"]
        assert sorted(p.name for p in (out / "cases" / name).iterdir()) == sorted(sweep.FIELD_FILES)
    return names


def _csv_rows(out: Path) -> list[dict]:
    """The cases of sweep.csv (its second line is the units row)."""
    import csv

    with open(out / "sweep.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows and rows[0]["index"] == "unit", "sweep.csv has no units row"
    return rows[1:]


class Counter:
    """Wraps a sweep case's solve (studies.error_bars.solve_with_error_bars, as the chain calls it) to count
    the cases solved."""

    def __init__(self, monkeypatch, fail_at=None, exception=KeyboardInterrupt):
        self.calls, self.fail_at, self.exception = 0, fail_at, exception
        self.original = chain.solve_with_error_bars
        monkeypatch.setattr(chain, "solve_with_error_bars", self)

    def __call__(self, *args, **kwargs):
        self.calls += 1
        if self.calls == self.fail_at:
            raise self.exception()
        return self.original(*args, **kwargs)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "warm"
    lines = []
    rows = sweep.run(coarse_scene(), _vary(), out, log=lines.append)
    return out, rows, lines


@pytest.fixture(scope="module")
def cold(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "cold"
    return out, sweep.run(coarse_scene(), _vary(), out, warm=False)


# -------------------------------------------------------------------------------------------- values


@pytest.mark.parametrize("text, expected", [
    ("geometry.fill_height=0.1:0.3:0.1", [0.1, 0.2, 0.3]),  # 0.1 + 2 * 0.1 = 0.30000000000000004 -> 0.3
    ("geometry.fill_height=0.3:0.1:-0.1", [0.3, 0.2, 0.1]),
    ("geometry.fill_height=0:1:0.3", [0.0, 0.3, 0.6, 0.9]),  # b not on the grid: left out
    ("geometry.fill_height=0.05", [0.05]),
    ("geometry.fill_height=0.05:0.05:0.01", [0.05]),
    ("geometry.fill_height = 0.04, 0.06,0.05", [0.04, 0.06, 0.05]),  # a list keeps its order
    ("geometry.fill_height=0.5,0.7*R_s", [0.045, 0.063]),
    ("geometry.fill_height=100:130:15*d", [0.05, 0.0575, 0.065]),
    ("drive.ring_angular_velocity=-0.02:0.02:0.02", [-0.02, 0.0, 0.02]),
    ("drive.disc_angular_velocity=1e-3,1e-2,1e-1", [1e-3, 1e-2, 1e-1]),
    ("solver.degree=1:3:1", [1, 2, 3]),
    ("solver.max_iterations=10,20", [10, 20]),
])
def test_parse_vary(text, expected):
    key, values = sweep.parse_vary(text, coarse_scene())
    assert key == text.split("=")[0].strip()
    assert values == expected and [type(v) for v in values] == [type(v) for v in expected]


def test_range_is_inclusive_and_the_same_both_ways():
    scene = coarse_scene()
    _, up = sweep.parse_vary("geometry.fill_height=0.39:0.84:0.01*R_s", scene)
    _, down = sweep.parse_vary("geometry.fill_height=0.84:0.39:-0.01*R_s", scene)
    assert len(up) == 46 and up[0] == 0.0351 and up[-1] == 0.0756
    assert down == up[::-1]  # bit for bit: a hysteresis loop visits the same scenes
    assert up == [float(f"{(39 + i) / 100 * 0.09:.12g}") for i in range(46)]
    assert sweep.parse_values("0.1:0.7:0.1") == [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]


@pytest.mark.parametrize("text, needles", [
    ("geometry.fil_height=0.1:0.2:0.1", ["geometry.fil_height", "fill_height"]),
    ("geom.fill_height=0.1", ["geom.fill_height", "geometry"]),
    ("name=1", ["'name'"]),
    ("geometry.fill_height", ["KEY=VALUES"]),
    ("geometry.fill_height=", ["no values"]),
    ("geometry.fill_height=0.1:0.2", ["start:stop:step"]),
    ("geometry.fill_height=0.1:0.2:0.05:1", ["start:stop:step"]),
    ("geometry.fill_height=0.1:0.2:0", ["step must not be 0"]),
    ("geometry.fill_height=0.1:0.2:-0.05", ["never reaches 0.2", "0.05"]),
    ("geometry.fill_height=0.2:0.1:0.05", ["never reaches 0.1", "-0.05"]),
    ("geometry.fill_height=0:1:1e-9", ["more than 100000"]),
    ("geometry.fill_height=0.1,,0.2", ["empty item"]),
    ("geometry.fill_height=abc", ["'abc' is not a number"]),
    ("geometry.fill_height=0.1,nan", ["'nan' is not finite"]),
    ("geometry.fill_height=0.5:0.7:0.1*R_x", ["unknown unit 'R_x'", "*R_s"]),
    ("mesh.cells=1,2", ["mesh.cells", "not a number"]),
    ("physics.centripetal_pressure=0,1", ["physics.centripetal_pressure", "not a number"]),
    ("physics.regularisation=1", ["physics.regularisation", "not a number"]),
    ("solver.degree=1.5,2", ["solver.degree", "integers", "1.5"]),
])
def test_parse_vary_rejects(text, needles):
    with pytest.raises(SceneError) as err:
        sweep.parse_vary(text, coarse_scene())
    message = str(err.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, (needle, message)


def test_plan_product_chain_and_chunks():
    scene = coarse_scene()
    vary = [("drive.disc_angular_velocity", [0.1, 0.2]), ("geometry.fill_height", [0.04, 0.05, 0.06])]
    cases = sweep.plan(scene, vary)
    assert [c.values for c in cases] == [{"drive.disc_angular_velocity": a, "geometry.fill_height": h}
                                         for a in (0.1, 0.2) for h in (0.04, 0.05, 0.06)]
    assert [c.scene.geometry.fill_height for c in cases] == [0.04, 0.05, 0.06] * 2
    assert [c.scene.drive.disc_angular_velocity for c in cases] == [0.1] * 3 + [0.2] * 3
    # along the last key; a row's first case from the previous row's first case (one step in one key)
    assert [c.previous for c in cases] == [None, 0, 1, 0, 3, 4]
    assert [c.previous for c in sweep.plan(scene, vary, processes=2)] == [None, 0, 1, None, 3, 4]
    # chunks [0, 1], [2, 3], [4], [5]: case 3 continues from case 0, in another chunk, so starts from rest
    assert [c.previous for c in sweep.plan(scene, vary, processes=4)] == [None, 0, None, None, None, None]
    assert [c.previous for c in sweep.plan(scene, vary, warm=False)] == [None] * 6
    assert [list(r) for r in sweep.chunks(5, 2)] == [[0, 1, 2], [3, 4]]
    assert [list(r) for r in sweep.chunks(2, 8)] == [[0], [1]]
    three = sweep.plan(scene, [("material.mu_s", [0.3, 0.35]), ("material.mu_2", [0.6, 0.7]),
                               ("drive.disc_angular_velocity", [0.1, 0.2])])
    assert [c.previous for c in three] == [None, 0, 0, 2, 0, 4, 4, 6]


def test_plan_validates_every_case_first():
    scene = coarse_scene()
    with pytest.raises(SceneError, match=r"case 2 \(geometry.outer_radius = 0.09\): geometry.disc_radius = 0.09: "
                                         r"must be smaller than geometry.outer_radius = 0.09"):
        sweep.plan(scene, [("geometry.outer_radius", [0.135, 0.1, 0.09])])
    with pytest.raises(SceneError, match="given more than once"):
        sweep.plan(scene, [("geometry.fill_height", [0.05]), ("geometry.fill_height", [0.06])])
    with pytest.raises(SceneError, match="nothing to sweep"):
        sweep.plan(scene, [])


@pytest.mark.parametrize("scene_file", ["paper_open", "fenistein2004", "annular_shear"])
def test_warm_fallback_is_a_stage_above_the_target_of_the_fastest_wall(scene_file):
    """A case's warm_fallback: a warm case one of whose stages ran above the target eps, which is relative to
    the fastest wall (scene.drive_scale), also in the cells whose disc is at rest (Fenistein's, the annulus)."""
    from types import SimpleNamespace

    from fem_couette.model.scene import drive_scale
    from fem_couette.solvers.newton import ContinuationResult, Stage

    scene = fem_couette.load_scene(ROOT / "demos" / "scenes" / f"{scene_file}.toml")
    target = scene.physics.regularisation_size * drive_scale(scene)

    def record(start, *eps):
        stages = [Stage(e, True, 3, "CONVERGED_FNORM_ABS", []) for e in eps]
        sol = SimpleNamespace(quantities=SimpleNamespace(row=dict), error_bars=None, converged=True, dofs=1,
                              continuation=ContinuationResult(stages))
        return chain.make_record(scene, "k", start, sol)

    assert not record("start", target, target)["warm_fallback"]  # straight to the target: the warm start held
    assert record("start", 100 * target, target)["warm_fallback"]  # the path from rest after it
    assert not record(None, 100 * target, target)["warm_fallback"]  # a cold case has no warm start to fail


def test_case_keys_name_the_scene_and_the_start():
    a, b = coarse_scene(), coarse_scene(**{"geometry.fill_height": 0.05})
    cold = sweep.case_key(a, None)
    assert cold == sweep.case_key(coarse_scene(), None) and len(cold) == 16
    assert len({cold, sweep.case_key(b, None), sweep.case_key(a, sweep.case_key(b, None)),
                sweep.case_key(a, "0123456789abcdef")}) == 4


# -------------------------------------------------------------------------------------------- solves


def test_warm_sweep_equals_cold_with_fewer_iterations(reference, cold):
    out, warm_rows, lines = reference
    cold_out, cold_rows = cold
    assert len(warm_rows) == 5 and all(API_KEYS <= set(r) for r in warm_rows)
    assert [r["height_ratio"] for r in warm_rows] == pytest.approx([0.5, 0.55, 0.6, 0.65, 0.7], rel=1e-12)
    assert [r["regime"] for r in warm_rows] == ["open"] * 4 + ["intermediate"]
    assert [r["warm"] for r in warm_rows] == [False, True, True, True, True]
    assert [r["warm"] for r in cold_rows] == [False] * 5
    assert [r["from"] for r in warm_rows] == [None] + [r["key"] for r in warm_rows[:-1]]
    assert not any(r["warm_fallback"] for r in warm_rows)
    _same_qois(warm_rows, cold_rows, 1e-6)
    assert warm_rows[0] == {**cold_rows[0], "wall_s": warm_rows[0]["wall_s"]}  # the same cold solve, same key
    warm_its = [r["newton_iterations"] for r in warm_rows]
    cold_its = [r["newton_iterations"] for r in cold_rows]
    assert all(w < c for w, c in zip(warm_its[1:], cold_its[1:])), (warm_its, cold_its)
    # the tables: sweep order, the swept key as a column, the same numbers as the rows
    table = _csv_rows(out)
    assert [int(r["index"]) for r in table] == [0, 1, 2, 3, 4]
    assert [float(r["geometry.fill_height"]) for r in table] == [0.045, 0.0495, 0.054, 0.0585, 0.063]
    assert [float(r["precession"]) for r in table] == [r["precession"] for r in warm_rows]
    assert [r["axis_centre"] for r in table][:4] == [""] * 4  # not defined for open flows
    stored = json.loads((out / "sweep.json").read_text())
    assert stored["rows"] == warm_rows and stored["complete"] and stored["cases"] == 5
    assert stored["vary"] == [["geometry.fill_height", [0.045, 0.0495, 0.054, 0.0585, 0.063]]]
    assert _complete_cases(out) == sorted(r["key"] for r in warm_rows)
    results = json.loads((out / warm_rows[2]["case_dir"] / "results.json").read_text())
    assert results["scene"]["geometry"]["fill_height"] == 0.054
    assert results["qoi"]["precession"] == warm_rows[2]["precession"]
    # progress: one line per case with index/total, the value, Newton iterations, time and ETA
    assert len(lines) == 5 and all(f"{i + 1}/5 geometry.fill_height=" in line and "ETA" in line
                                   for i, line in enumerate(lines))
    assert f"{warm_its[1]} Newton its" in lines[1] and "warm" in lines[1] and "cold" in lines[0]


def test_resume_solves_only_what_is_missing(reference, tmp_path, monkeypatch):
    ref_out, ref_rows, _ = reference
    out = tmp_path / "resume"
    first = sweep.run(coarse_scene(), _vary("geometry.fill_height=0.5:0.6:0.05*R_s"), out)
    counter = Counter(monkeypatch)
    rows = sweep.run(coarse_scene(), _vary(), out)
    assert counter.calls == 2
    assert rows[:3] == first
    # the field of case 2 was reloaded from its omega.npz: the same chain, keys and Newton path as in one go
    assert [r["key"] for r in rows] == [r["key"] for r in ref_rows]
    assert [r["newton_iterations"] for r in rows] == [r["newton_iterations"] for r in ref_rows]
    _same_qois(rows, ref_rows, 1e-9)
    again = sweep.run(coarse_scene(), _vary(), out)
    assert counter.calls == 2 and again == rows
    assert json.loads((out / "sweep.json").read_text())["rows"] == rows


def test_decreasing_sweep_does_not_reuse_increasing_cases(reference, tmp_path, monkeypatch):
    ref_out, ref_rows, _ = reference
    out = tmp_path / "loop"
    shutil.copytree(ref_out, out)
    counter = Counter(monkeypatch)
    down = sweep.run(coarse_scene(), _vary("geometry.fill_height=0.6:0.5:-0.05*R_s"), out)
    assert counter.calls == 3  # 0.6 cold, then warm from above: none of these starts is stored
    assert not {r["key"] for r in down} & {r["key"] for r in ref_rows}
    assert [r["warm"] for r in down] == [False, True, True]
    _same_qois(down, ref_rows[2::-1], 1e-6)  # one branch here: the same flows
    cold_again = sweep.run(coarse_scene(), _vary("geometry.fill_height=0.5*R_s"), out, warm=False)
    assert counter.calls == 3 and cold_again[0]["key"] == ref_rows[0]["key"]  # a cold case is shared


@pytest.mark.parametrize("where", ["solve", "write"])
def test_interrupted_sweep_keeps_finished_cases(reference, tmp_path, monkeypatch, where):
    _, ref_rows, _ = reference
    out = tmp_path / "interrupted"
    if where == "solve":  # Ctrl-C while the third case is being solved
        Counter(monkeypatch, fail_at=3)
    else:  # ... while its fields are being written (after a part of solution.h5)
        original, calls = io.write_fields, []

        def write_fields(sol, path):
            calls.append(path)
            original(sol, path)
            if len(calls) == 3:
                assert path.parent.name.startswith(".") and path.exists()
                raise KeyboardInterrupt
        monkeypatch.setattr(io, "write_fields", write_fields)
    with pytest.raises(sweep.Interrupted) as err:
        sweep.run(coarse_scene(), _vary(), out)
    assert isinstance(err.value, KeyboardInterrupt)
    assert (err.value.stored, err.value.total) == (2, 5) and "2 of 5 cases" in str(err.value)
    assert _complete_cases(out) == sorted(r["key"] for r in ref_rows[:2])
    # nothing stray: the store's files and the marker of the output-folder rule (fem_couette.folders)
    assert sorted(p.name for p in out.iterdir() if p.name != folders.MARKER) == ["cases", "sweep.csv", "sweep.json",
                                                                                "sweep.xdmf"]
    assert folders.read_marker(out)["files"] == ["cases/", "sweep.csv", "sweep.json", "sweep.xdmf"]
    table = json.loads((out / "sweep.json").read_text())
    assert not table["complete"] and [r["key"] for r in table["rows"]] == [r["key"] for r in ref_rows[:2]]
    assert [r["key"] for r in _csv_rows(out)] == [r["key"] for r in ref_rows[:2]]
    assert (out / "sweep.xdmf").read_text().count("<Time ") == 2


def test_failed_case_is_a_row_not_a_crash(tmp_path, monkeypatch):
    """A Newton failure is stored with its diagnosis; the next case starts from rest; the CLI exits 3."""
    scene = coarse_scene(**{"solver.max_iterations": 2, "solver.max_cuts": 0})  # cannot converge from rest
    out = tmp_path / "fails"
    rows = sweep.run(scene, [("geometry.fill_height", [0.045, 0.0495])], out)
    assert [r["converged"] for r in rows] == [False, False] and [r["warm"] for r in rows] == [False, False]
    assert all("Newton" in r["diagnosis"] or "stage" in r["diagnosis"] for r in rows), rows
    assert all((out / r["case_dir"] / "case.json").exists() for r in rows)
    assert "<Time " not in (out / "sweep.xdmf").read_text()
    counter = Counter(monkeypatch)
    assert sweep.run(scene, [("geometry.fill_height", [0.045, 0.0495])], out) == rows and counter.calls == 0


@pytest.mark.parametrize("rheology", ["nonlocal", "local"])
def test_a_nonlocal_chain_goes_cold_after_a_failed_warm_start(tmp_path, monkeypatch, rheology):
    """After a non-local case whose warm start failed (warm_fallback), the rest of its chain starts from rest,
    under the cold keys, and a resumed run walks the same chain; a local chain stays warm. The solves are
    stand-ins (records only): what is tested is the chain's choice of starts."""
    scene = coarse_scene(**{"material.rheology": rheology})
    cases = sweep.plan(scene, _vary("geometry.fill_height=0.5:0.65:0.05*R_s", scene))
    solved = []

    def stand_in(case, key, start, source, comm):
        solved.append(case.index)
        record = chain.make_record(case.scene, key, start)
        record.update(converged=True, warm_fallback=start is not None and case.index == 1)
        return record, None, True

    monkeypatch.setattr(chain, "solve_case", stand_in)
    monkeypatch.setattr(chain, "load_field", lambda path, comm: object())  # the stored neighbour's field
    out = tmp_path / rheology
    (out / "cases").mkdir(parents=True)  # as sweep.run makes it
    rows = chain.run_chain(cases, out, MPI.COMM_WORLD, lambda row, new: None)
    assert solved == [0, 1, 2, 3]
    expected_warm = [False, True, False, False] if rheology == "nonlocal" else [False, True, True, True]
    assert [r["warm"] for r in rows] == expected_warm
    assert [r["key"] for r in rows] == [sweep.case_key(c.scene, r["from"]) for c, r in zip(cases, rows)]
    if rheology == "nonlocal":
        assert rows[1]["from"] == rows[0]["key"] and rows[2]["from"] is None and rows[3]["from"] is None

    # resumed: every case is found under the key the uninterrupted run stored it under, none is solved again
    solved.clear()
    again = chain.run_chain(cases, out, MPI.COMM_WORLD, lambda row, new: None)
    assert solved == [] and [r["key"] for r in again] == [r["key"] for r in rows]
    assert [r["key"] for r in chain.stored_rows(cases, out, MPI.COMM_WORLD)] == [r["key"] for r in rows]


def test_two_processes_equal_serial(reference, tmp_path):
    _, ref_rows, _ = reference
    lines = []
    rows = sweep.run(coarse_scene(), _vary(), tmp_path / "two", processes=2, log=lines.append)
    assert [r["index"] for r in rows] == [0, 1, 2, 3, 4]
    assert [r["warm"] for r in rows] == [False, True, True, False, True]  # chunks 0-2 and 3-4
    assert [r["key"] for r in rows[:3]] == [r["key"] for r in ref_rows[:3]]  # the first chain is the serial one
    _same_qois(rows, ref_rows, 1e-6)
    assert len(lines) == 5 and sorted(line.split("]")[1].split()[0] for line in lines) == [f"{i}/5" for i in
                                                                                           range(1, 6)]
    assert _complete_cases(tmp_path / "two") == sorted(r["key"] for r in rows)


# -------------------------------------------------------------------------------------- command line


def _main(args: list[str]) -> int:
    """cli.main in process; argparse's own errors exit (SystemExit) with the code."""
    try:
        return cli.main(args)
    except SystemExit as done:
        return done.code


def _cli(*args, cwd=ROOT, mpi=0, timeout=600, check=True):
    command = [sys.executable, "-m", "fem_couette", *map(str, args)]
    if mpi:
        command = [str(MPIEXEC), "-n", str(mpi), *command]
    done = subprocess.run(command, capture_output=True, text=True, timeout=timeout, cwd=cwd)
    if check:
        assert done.returncode == 0, (done.stdout[-3000:], done.stderr[-3000:])
    return done


@pytest.mark.skipif(not MPIEXEC.exists(), reason="the venv has no mpiexec (the mpich wheel provides it)")
@pytest.mark.parametrize("mode", ["cold", "warm"])
def test_mpiexec_equals_serial(reference, cold, tmp_path, mode):
    ref_rows = reference[1] if mode == "warm" else cold[1]
    out = tmp_path / "mpi"
    _cli("sweep", _scene_file(tmp_path), "--vary", HEIGHTS, "--out", out, "--quiet",
         *(["--cold"] if mode == "cold" else []), mpi=2, timeout=300)
    rows = json.loads((out / "sweep.json").read_text())["rows"]
    assert [r["key"] for r in rows] == [r["key"] for r in ref_rows]  # the same chain, so the same keys
    assert [r["newton_iterations"] for r in rows] == [r["newton_iterations"] for r in ref_rows]
    # Not closer than two 2-rank runs of the same sweep agree with each other: those differ by up to 1.1e-8
    # (the erf width of the widest band, 0.2 R_s; 4e-10 for the next one), because the converged fields agree to
    # the Newton tolerance, not to round-off, and MUMPS's distributed LU does not sum in a fixed order.
    _same_qois(rows, ref_rows, 1e-7)
    assert json.loads((out / rows[0]["case_dir"] / "results.json").read_text())["mpi_processes"] == 2


PVPYTHON = shutil.which("pvpython")
FRAMES = r'''
import json, sys
from paraview import servermanager, simple
from vtkmodules.util.numpy_support import vtk_to_numpy

reader = simple.Xdmf3ReaderT(FileName=[sys.argv[1]])
reader.UpdatePipeline()
steps = [float(t) for t in reader.TimestepValues]
animation = simple.GetAnimationScene()
animation.UpdateAnimationUsingDataTimeSteps()
frames = []
for t in steps:
    animation.AnimationTime = t
    reader.UpdatePipeline(time=t)
    data = servermanager.Fetch(reader)
    leaves = [data]
    if data.IsA("vtkCompositeDataSet"):
        leaves, it = [], data.NewIterator()
        it.SkipEmptyNodesOn()
        it.InitTraversal()
        while not it.IsDoneWithTraversal():
            leaves.append(it.GetCurrentDataObject())
            it.GoToNextItem()
    leaf = [b for b in leaves if b.GetPointData().GetArray("Omega") is not None][0]
    points = leaf.GetPointData()
    omega = vtk_to_numpy(points.GetArray("Omega"))
    x = vtk_to_numpy(leaf.GetPoints().GetData())
    top = max((i for i in range(len(x)) if x[i, 0] == 0.0), key=lambda i: x[i, 1])
    frames.append({"time": t, "points": int(leaf.GetNumberOfPoints()), "cells": int(leaf.GetNumberOfCells()),
                   "arrays": sorted(points.GetArrayName(k) for k in range(points.GetNumberOfArrays())),
                   "types": sorted({points.GetArray(k).GetClassName() for k in range(points.GetNumberOfArrays())}),
                   "min": float(omega.min()), "max": float(omega.max()), "height": float(x[top, 1]),
                   "top": float(omega[top])})
print(json.dumps({"steps": steps, "frames": frames}))
'''


@pytest.mark.skipif(PVPYTHON is None and os.environ.get("CI") != "true",
                    reason="ParaView's pvpython is not installed (./run installs it in CI)")
def test_series_steps_through_the_sweep_in_paraview(reference, tmp_path):
    """ParaView (Xdmf3ReaderT) reads sweep.xdmf as 5 time steps, each on its own case's mesh, float64."""
    from test_paraview import _clean_environment

    out, rows, _ = reference
    script = tmp_path / "frames.py"
    script.write_text(FRAMES)
    done = subprocess.run([PVPYTHON, str(script), str((out / "sweep.xdmf").absolute())], capture_output=True,
                          text=True, timeout=300, env=_clean_environment())
    assert done.returncode == 0, done.stderr[-3000:]
    seen = json.loads([line for line in done.stdout.splitlines() if line.startswith("{")][0])
    assert seen["steps"] == [0.0, 1.0, 2.0, 3.0, 4.0]
    for frame, row in zip(seen["frames"], rows, strict=True):
        with np.load(out / row["case_dir"] / "omega.npz") as field:
            vertices, triangles = len(field["points"]), len(field["cells"])
        assert (frame["points"], frame["cells"]) == (vertices, triangles)
        assert frame["arrays"] == FIELDS and frame["types"] == ["vtkTypeFloat64Array"]
        assert abs(frame["min"]) <= 1e-12 and abs(frame["max"] - 0.16) <= 1e-12
        assert frame["height"] == pytest.approx(row["values"]["geometry.fill_height"], rel=1e-12)
        assert frame["top"] == pytest.approx(row["omega_top"], rel=1e-12, abs=1e-15)
        assert 1 - frame["top"] / 0.16 == pytest.approx(row["precession"], rel=1e-9, abs=1e-12)
    assert len({f["points"] for f in seen["frames"]}) == 5  # a new mesh for every H


@pytest.mark.parametrize("args, needles", [
    (["--vary", "geometry.fil_height=0.1"], ["geometry.fil_height", "fill_height"]),
    (["--vary", "geometry.fill_height=0.5:0.7:-0.05*R_s"], ["--vary", "never reaches 0.7"]),
    (["--vary", "geometry.fill_height=0.5:0.7:0.05*cm"], ["unknown unit 'cm'"]),
    (["--vary", "geometry.fill_height=-0.1:0.1:0.1*R_s"], ["case 0", "geometry.fill_height = -0.009", "positive"]),
    (["--vary", "geometry.outer_radius=0.135,0.05"], ["case 1", "geometry.disc_radius", "geometry.outer_radius"]),
    (["--vary", "mesh.cells=8"], ["mesh.cells", "not a number"]),
    ([], ["nothing to sweep"]),
    (["--vary", "geometry.fill_height=0.05", "--processes", "0"], ["--processes 0"]),
    (["--vary", "geometry.fill_height=0.05", "--processes", "two"], ["--processes", "'two'"]),
    (["--vary", "geometry.fill_height=0.05", "--set", "solver.degree=7"], ["solver.degree", "7"]),
    (["--vary", "geometry.fill_height=0.05", "--bogus"], ["unrecognized arguments", "--bogus"]),
])
def test_sweep_command_errors(capsys, tmp_path, args, needles):
    from test_bad_input import _check_one_line_error

    out = tmp_path / "runs" / "never"
    capsys.readouterr()
    code = _main(["sweep", str(_scene_file(tmp_path)), "--out", str(out), "--quiet", *args])
    captured = capsys.readouterr()
    assert code == cli.EXIT_INPUT == 2
    _check_one_line_error(captured.err, *needles)
    assert not (tmp_path / "runs").exists()


def test_sweep_command_exit_3_on_failed_cases(capsys, tmp_path):
    code = cli.main(["sweep", str(_scene_file(tmp_path)), "--out", str(tmp_path / "out"), "--quiet",
                     "--vary", "geometry.fill_height=0.045", "--set", "solver.max_iterations=2",
                     "--set", "solver.max_cuts=0"])
    err = capsys.readouterr().err
    assert code == cli.EXIT_CONVERGENCE == 3
    assert len(err.splitlines()) == 1 and "1 of 1 cases did not converge" in err and "sweep.csv" in err
    assert len(_csv_rows(tmp_path / "out")) == 1


def _interrupt_sweep(command: list, tmp_path: Path, how: str, total: int
                     ) -> tuple[Path, subprocess.Popen, str, str, int]:
    """Run the sweep, and send it ``how`` once it has stored a case and before it has stored them all.

    The child is stopped (SIGSTOP) while the test counts its cases and signals it, so the signal lands during
    the sweep however late this process gets the processor (seen on a loaded CI machine: all 17 cases stored
    before the signal); a sweep that finished before the stop is run again, into a new folder, at most three
    times. ``command`` ends in ``--out``. Returns that folder, the process, its output, and the number of cases
    stored when the signal was sent."""
    for attempt in range(3):
        out = tmp_path / f"out{attempt}"
        process = subprocess.Popen([*command, str(out)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                   text=True)
        deadline = time.monotonic() + 300
        while not ((out / "cases").exists() and any(not p.name.startswith(".") for p in (out / "cases").iterdir())):
            assert process.poll() is None and time.monotonic() < deadline, process.communicate()
            time.sleep(0.05)
        process.send_signal(signal.SIGSTOP)
        stored = sum(not p.name.startswith(".") for p in (out / "cases").iterdir())
        if process.poll() is None and stored < total:
            process.send_signal(getattr(signal, how))
            process.send_signal(signal.SIGCONT)
            stdout, stderr = process.communicate(timeout=300)
            return out, process, stdout, stderr, stored
        process.send_signal(signal.SIGCONT)
        process.communicate(timeout=300)
    raise AssertionError(f"the sweep stored all {total} cases before this test could stop it, three times")


@pytest.mark.parametrize("how", ["SIGINT", "SIGKILL"])
def test_sweep_command_interrupted(reference, tmp_path, how):
    """Ctrl-C: exit 130, one line, the finished cases complete and in the table. A killed sweep: every case
    folder complete, the table lists only stored cases, and the same command resumes and finishes it."""
    _, ref_rows, _ = reference
    # the console script's own entry with Python's own SIGINT handler: a test run started in the background
    # (cmd &) ignores SIGINT, and its children inherit that
    entry = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
             "sys.argv[0] = 'fem-couette'; from fem_couette.entry import run; run()")
    command = [sys.executable, "-c", entry, "sweep", str(_scene_file(tmp_path)), "--vary", HEIGHTS,
               "--out"]
    out, process, stdout, stderr, signalled_at = _interrupt_sweep(command, tmp_path, how, total=5)
    cases = set(_complete_cases(out))
    assert signalled_at <= len(cases) < 5, (signalled_at, process.returncode, stdout[-2000:], stderr)
    if how == "SIGINT":
        assert process.returncode == cli.EXIT_INTERRUPTED == 130, (stdout, stderr)
        line = stderr.strip()
        assert "\n" not in line and line.startswith("fem-couette: error: interrupted:") and "resume" in line
        assert f"{len(cases)} of 5 cases" in line
        keys = [r["key"] for r in _csv_rows(out)]
        assert set(keys) == cases and len(keys) == len(cases)
        assert keys == [r["key"] for r in ref_rows][:len(keys)]  # the reference's chain, in order
        assert stdout.count("/5 geometry.fill_height=") == len(cases)
        return
    assert process.returncode == -signal.SIGKILL
    if (out / "sweep.csv").exists():
        assert {r["key"] for r in _csv_rows(out)} <= cases
    (out / "cases" / ".0123456789abcdef.partial-deadbeef").mkdir()  # as a kill during a write leaves it
    done = _cli("sweep", _scene_file(tmp_path), "--vary", HEIGHTS, "--out", out)
    assert done.stdout.count("stored (") == len(cases) and "5 converged" in done.stdout
    assert _complete_cases(out) == sorted(r["key"] for r in ref_rows)
    assert [r["key"] for r in _csv_rows(out)] == [r["key"] for r in ref_rows]


# ------------------------------------------------------------------------------------------- coulomb


def test_coulomb_command(tmp_path):
    out = tmp_path / "coulomb"
    done = _cli("coulomb", "demos/scenes/paper_transition.toml", "--out", out, "--heights", "0.6,0.72,0.8",
                "--quiet")
    switch_line, range_line, scene_line = done.stdout.strip().splitlines()
    data = json.loads((out / "coulomb.json").read_text())
    switch = data["switch_height"]
    low, high = data["coexistence"]["low"], data["coexistence"]["high"]
    assert switch_line == f"paper_transition: switch height H/R_s = {switch:.6f}"
    assert range_line == f"coexistence of open and closed minima: {low:.6f} < H/R_s < {high:.6f}"
    assert 0.69 < low < switch < high < 0.75 and switch == pytest.approx(0.72563, abs=1e-5)
    assert "H/R_s = 0.7028: the open band is selected" in scene_line
    assert data["surface_pressure"] == 0 and data["outer_radius"] == pytest.approx(1.5, rel=1e-15)
    assert [r["selected"] for r in data["rows"]] == ["open", "open", "closed"]
    assert data["rows"][0]["closed_axis_height"] is None and data["rows"][2]["open_surface_radius"] is None
    assert 0 < data["rows"][1]["closed_axis_height"] < data["rows"][1]["open_surface_radius"] < 1
    table = _csv_rows_file(out / "coulomb.csv")
    assert [float(r["height_ratio"]) for r in table] == [0.6, 0.72, 0.8]
    assert float(table[1]["open_torque"]) == data["rows"][1]["open_torque"]
    assert (out / "coulomb.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _csv_rows_file(path: Path) -> list[dict]:
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_coulomb_units_follow_the_scene(tmp_path):
    """A surcharge and a wider cell enter in units of phi rho_s g R_s and R_s."""
    scene = fem_couette.load_scene(None, {"physics.surface_pressure": 0.6 * 2450 * 9.81 * 0.09 * 0.25,
                                          "geometry.outer_radius": 0.18})
    study = companion.coulomb_study(scene, [0.5], tmp_path / "c", comm=fem_couette.studies.sweep.MPI.COMM_SELF)
    assert study["surface_pressure"] == pytest.approx(0.25, rel=1e-12) and study["outer_radius"] == 2.0
    from fem_couette.analysis import coulomb

    expected = coulomb.open_band(0.5, 0.25, 2.0)
    assert study["rows"][0]["open_surface_radius"] == pytest.approx(expected.end, rel=1e-12)


@pytest.mark.parametrize("args, needles", [
    (["--heights", "0,1"], ["--heights", "positive"]),
    (["--heights", "1:2"], ["--heights", "start:stop:step"]),
    (["--set", "drive.gravity=0", "--set", "physics.surface_pressure=10"], ["drive.gravity", "gravity"]),
    (["-snes_monitor"], ["unrecognized arguments", "-snes_monitor"]),
])
def test_coulomb_command_errors(capsys, tmp_path, args, needles):
    from test_bad_input import _check_one_line_error

    out = tmp_path / "runs" / "never"
    code = _main(["coulomb", str(ROOT / "demos/scenes/paper_open.toml"), "--out", str(out), "--quiet", *args])
    assert code == 2
    _check_one_line_error(capsys.readouterr().err, *needles)
    assert not (tmp_path / "runs").exists()


def test_api_signatures():
    """The names the paper-reproduction studies build on."""
    import inspect

    assert list(inspect.signature(sweep.parse_vary).parameters) == ["text", "scene"]
    parameters = inspect.signature(sweep.run).parameters
    assert list(parameters) == ["scene", "vary", "out", "processes", "warm", "comm", "log", "force"]
    assert (parameters["processes"].default, parameters["warm"].default, parameters["log"].default) == (1, True, None)
