"""The command line's own surface: --version, the top-level help with every command and exit code, and the
warm start from an earlier result folder (solve --initial DIR)."""

import json
import subprocess
import sys
import time

import pytest
from conftest import toml_document

from fem_couette import __version__, cli

TINY = {"mesh": {"kind": "uniform", "cells": [16, 8]}, "solver": {"degree": 1}, "physics": {"regularisation_size": 1e-3}}


def _run(*args, cwd):
    return subprocess.run([sys.executable, "-m", "fem_couette", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def test_version_and_help(tmp_path):
    done = _run("--version", cwd=tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == f"fem-couette {__version__}"
    done = _run("--help", cwd=tmp_path)
    assert done.returncode == 0
    for command in ("solve", "spinup", "converge", "sweep", "coulomb", "reproduce", "show"):
        assert command in done.stdout
    for code in cli.EXIT_CODES:
        assert f"  {code} " in done.stdout, code


def test_initial_starts_from_an_earlier_result(tmp_path):
    """--initial DIR0 (a result at H = 0.050 m) for H = 0.051 m: the same answer as from rest, in fewer Newton
    iterations; a folder without omega.npz is refused with one line."""
    scene = tmp_path / "scene.toml"
    scene.write_text(toml_document(TINY))
    first = _run("solve", scene, "--out", tmp_path / "first", "--set", "geometry.fill_height=0.050", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    records = {}
    for name, extra in (("cold", []), ("warm", ["--initial", tmp_path / "first"])):
        done = _run("solve", scene, "--out", tmp_path / name, "--set", "geometry.fill_height=0.051", *extra,
                    cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        records[name] = json.loads((tmp_path / name / "results.json").read_text())
    cold, warm = records["cold"], records["warm"]
    assert warm["newton_iterations"]["total"] < cold["newton_iterations"]["total"]
    assert abs(warm["quantities"]["surface_centre"] - cold["quantities"]["surface_centre"]) < 1e-6
    assert abs(warm["quantities"]["torque"] - cold["quantities"]["torque"]) < 1e-8 * abs(cold["quantities"]["torque"])
    empty = tmp_path / "empty"
    empty.mkdir()
    done = _run("solve", scene, "--out", tmp_path / "none", "--initial", empty, cwd=tmp_path)
    assert done.returncode == 2 and len(done.stderr.splitlines()) == 1 and "--initial" in done.stderr
    assert not (tmp_path / "none").exists()


def test_quantities_have_units_in_results_json(tmp_path):
    """Units of every quantity; wall_time's total holds every phase, the process's start-up included, and is
    no longer than the process measured from outside."""
    scene = tmp_path / "scene.toml"
    scene.write_text(toml_document(TINY))
    t0 = time.monotonic()
    assert _run("solve", scene, "--out", tmp_path / "out", cwd=tmp_path).returncode == 0
    outside = time.monotonic() - t0
    record = json.loads((tmp_path / "out" / "results.json").read_text())
    w = record["wall_time"]
    # the interpreter and the imports of DOLFINx and PETSc: never instant
    assert 0.05 < w["startup"] < w["total"] <= outside
    assert w["total"] == pytest.approx(w["startup"] + w["mesh"] + w["setup"] + w["solve"] + w["analysis"]
                                       + w["error_bars"] + w["output"], rel=0.05)
    assert record["schema_version"] == 2
    assert set(record["quantities"]) <= set(record["units"])
    assert record["units"]["torque"] == "N m" and record["units"]["surface_centre"] == "R_s"
    assert "numeric_factorisations" not in record["wall_time"]
    assert record["wall_time"]["total"] >= record["wall_time"]["output"] > 0


def test_the_fast_exit_keeps_every_line_printed(tmp_path):
    """cli.run ends with os._exit after the exit handlers: PETSc's monitors, printed through C's stdio into a
    file, and the one line are all there, as with the interpreter's ordinary exit (main() then sys.exit)."""
    scene = tmp_path / "scene.toml"
    scene.write_text(toml_document(TINY))
    outputs = {}
    for name, start in (("fast", "from fem_couette.entry import run; run()"),
                        ("ordinary", "import sys; from fem_couette import cli; sys.exit(cli.main())")):
        with open(tmp_path / f"{name}.txt", "w") as out:
            done = subprocess.run([sys.executable, "-c", start, "solve", str(scene), "--out", str(tmp_path / name),
                                   "-snes_monitor"], cwd=tmp_path, stdout=out, stderr=subprocess.STDOUT, timeout=300)
        assert done.returncode == 0
        outputs[name] = (tmp_path / f"{name}.txt").read_text().splitlines()
    monitors = {name: [line for line in lines if "SNES Function norm" in line] for name, lines in outputs.items()}
    assert len(monitors["fast"]) == len(monitors["ordinary"]) > 0
    assert outputs["fast"][-1].startswith("scene: ") and outputs["ordinary"][-1].startswith("scene: ")
