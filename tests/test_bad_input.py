"""Bad input through the command line: exit code, a one-line error that names the culprit, and an output
folder with a previous good result left exactly as it was (no half-written mix, no stray temporary folders).

Every solve here is tiny (uniform 8 x 4 mesh, P1), so the whole module runs in a few seconds.
"""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import toml_document

from fem_couette import cli

TINY_SCENE = {
    "mesh": {"kind": "uniform", "cells": [8, 4]},
    "solver": {"degree": 1},
    "physics": {"regularisation_size": 1e-2},
}

# Newton that cannot make it: one iteration per stage, no step cuts, a small target regularisation.
NEWTON_FAILURE_SCENE = {
    "mesh": {"kind": "uniform", "cells": [8, 4]},
    "solver": {"degree": 1, "max_iterations": 1, "max_cuts": 0},
    "physics": {"regularisation_size": 1e-3},
}


def _tiny_with(changes: dict) -> dict:
    """The tiny scene with sections or keys added or replaced (so that a missed check still solves cheaply)."""
    scene = {section: dict(values) for section, values in TINY_SCENE.items()}
    for section, values in changes.items():
        if isinstance(values, dict) and isinstance(scene.get(section), dict):
            scene[section].update(values)
        else:
            scene[section] = values
    return scene


TINY = toml_document(TINY_SCENE)
NEWTON_FAILURE = toml_document(NEWTON_FAILURE_SCENE)


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _snapshot(directory: Path) -> dict[str, bytes]:
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file()}


def _check_one_line_error(err: str, *needles: str) -> str:
    assert "Traceback" not in err, err
    lines = err.splitlines()
    assert len(lines) == 1, f"expected exactly one line on stderr, got {len(lines)}:\n{err}"
    line = lines[0]
    assert line.startswith("fem-couette: error:"), line
    for needle in needles:
        assert needle.lower() in line.lower(), f"{needle!r} not in {line!r}"
    return line


# ---------------------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def good_result(tmp_path_factory) -> Path:
    """One tiny converged solve per module: the 'previous good result' that bad runs must not touch."""
    base = tmp_path_factory.mktemp("good")
    scene = _write(base / "tiny.toml", TINY)
    out = base / "result"
    assert cli.main(["solve", str(scene), "--out", str(out), "--quiet"]) == 0
    assert {"results.json", "solution.xdmf", "solution.h5", "omega.png"} <= {p.name for p in out.iterdir()}
    assert json.loads((out / "results.json").read_text())["converged"] is True
    return out


class Previous:
    """A copy of the good result at ``runs/DIR``, alone in its parent, and a snapshot of its bytes."""

    def __init__(self, root: Path, good: Path):
        self.parent = root / "runs"
        self.parent.mkdir()
        self.dir = self.parent / "DIR"
        shutil.copytree(good, self.dir)
        self.snapshot = _snapshot(self.dir)

    def check_untouched(self) -> None:
        assert sorted(os.listdir(self.parent)) == ["DIR"], (
            f"stray entries beside DIR: {sorted(os.listdir(self.parent))}")
        assert _snapshot(self.dir) == self.snapshot, "the previous result was changed"


@pytest.fixture
def previous(tmp_path, good_result) -> Previous:
    return Previous(tmp_path, good_result)


@pytest.fixture
def tiny(tmp_path) -> Path:
    return _write(tmp_path / "tiny.toml", TINY)


# ---------------------------------------------------------------------------------------------- cases

# (id, --set assignments on the tiny scene, strings the error line must contain)
SET_CASES = [
    ("disc_radius-negative", ["geometry.disc_radius=-0.1"], ["geometry.disc_radius", "-0.1"]),
    ("disc_radius-zero", ["geometry.disc_radius=0"], ["geometry.disc_radius", "0.0"]),
    ("outer_radius-negative", ["geometry.outer_radius=-0.2"], ["geometry.outer_radius", "-0.2"]),
    ("outer_radius-zero", ["geometry.outer_radius=0.0"], ["geometry.outer_radius", "0.0"]),
    ("fill_height-negative", ["geometry.fill_height=-0.05"], ["geometry.fill_height", "-0.05"]),
    ("fill_height-zero", ["geometry.fill_height=0"], ["geometry.fill_height", "0.0"]),
    ("fill_height-nan", ["geometry.fill_height=nan"], ["geometry.fill_height", "nan"]),
    ("fill_height-inf", ["geometry.fill_height=inf"], ["geometry.fill_height", "inf"]),
    ("grain_diameter-negative", ["material.grain_diameter=-5e-4"], ["material.grain_diameter", "-0.0005"]),
    ("grain_diameter-zero", ["material.grain_diameter=0"], ["material.grain_diameter", "0.0"]),
    ("mesh_size-negative", ["mesh.size=-8"], ["mesh.size", "-8.0"]),
    ("mesh_size-zero", ["mesh.size=0"], ["mesh.size", "0.0"]),
    ("disc_radius-above-outer", ["geometry.disc_radius=0.2"],
     ["geometry.disc_radius", "0.2", "geometry.outer_radius", "0.135"]),
    ("disc_radius-equals-outer", ["geometry.disc_radius=0.1", "geometry.outer_radius=0.1"],
     ["geometry.disc_radius", "0.1", "geometry.outer_radius"]),
    ("mu_2-below-mu_s", ["material.mu_s=0.4", "material.mu_2=0.3"],
     ["material.mu_2", "0.3", "material.mu_s", "0.4"]),
    ("mu_2-equals-mu_s", ["material.mu_s=0.4", "material.mu_2=0.4"], ["material.mu_2", "0.4", "material.mu_s"]),
    ("volume_fraction-above-1", ["material.volume_fraction=1.5"], ["material.volume_fraction", "1.5"]),
    ("unknown-key", ["geometry.fil_height=0.1"], ["geometry.fil_height", "fill_height"]),
    ("unknown-section", ["geom.fill_height=0.1"], ["geom", "geometry"]),
    ("string-for-number-bare", ["geometry.fill_height=abc"], ["geometry.fill_height", "abc"]),
    ("string-for-number-quoted", ['geometry.fill_height="0.1"'], ["geometry.fill_height", "'0.1'"]),
    ("bool-for-float", ["geometry.fill_height=true"], ["geometry.fill_height", "true"]),
    ("float-for-int", ["solver.degree=1.5"], ["solver.degree", "1.5"]),
    ("bad-cells", ["mesh.cells=[8]"], ["mesh.cells", "[8]"]),
    ("regularisation-bogus", ["physics.regularisation=bogus"], ["physics.regularisation", "bogus"]),
    ("degree-7", ["solver.degree=7"], ["solver.degree", "7"]),
    ("set-without-equals", ["geometry.fill_height"], ["--set", "geometry.fill_height"]),
    ("set-without-section", ["fill_height=0.1"], ["--set", "fill_height"]),
]

# (id, scene file text, strings the error line must contain)
TOML_CASES = [
    ("disc_radius-negative", {"geometry": {"disc_radius": -0.1}}, ["geometry.disc_radius", "-0.1"]),
    ("outer_radius-zero", {"geometry": {"outer_radius": 0}}, ["geometry.outer_radius", "0.0"]),
    ("fill_height-zero", {"geometry": {"fill_height": 0.0}}, ["geometry.fill_height", "0.0"]),
    ("grain_diameter-negative", {"material": {"grain_diameter": -1e-3}}, ["material.grain_diameter", "-0.001"]),
    ("mesh_size-zero", {"mesh": {"size": 0}}, ["mesh.size", "0.0"]),
    ("disc_radius-above-outer", {"geometry": {"disc_radius": 0.14, "outer_radius": 0.13}},
     ["geometry.disc_radius", "0.14", "geometry.outer_radius", "0.13"]),
    ("mu_2-below-mu_s", {"material": {"mu_s": 0.5, "mu_2": 0.45}}, ["material.mu_2", "0.45", "0.5"]),
    ("volume_fraction-above-1", {"material": {"volume_fraction": 1.01}}, ["material.volume_fraction", "1.01"]),
    ("unknown-key", {"geometry": {"fil_height": 0.1}}, ["geometry.fil_height", "fill_height"]),
    ("unknown-section", {"geom": {"fill_height": 0.1}}, ["'geom'", "geometry"]),
    ("section-not-a-table", {"geometry": 0.1}, ["geometry", "0.1", "table"]),
    ("string-for-number", {"geometry": {"fill_height": "0.1"}}, ["geometry.fill_height", "'0.1'"]),
    ("bool-for-float", {"material": {"mu_s": True}}, ["material.mu_s", "true"]),
    ("regularisation-bogus", {"physics": {"regularisation": "bogus"}}, ["physics.regularisation", "bogus"]),
    ("degree-7", {"solver": {"degree": 7}}, ["solver.degree", "7"]),
    ("band_guide-bogus", {"mesh": {"band_guide": "guessed"}}, ["mesh.band_guide", "guessed", "computed"]),
    ("guide_coarsening-below-1", {"mesh": {"guide_coarsening": 0.5}}, ["mesh.guide_coarsening", "0.5"]),
]

INVALID_TOML = "[geometry\nfill_height = 0.1\n"


def _solve(capsys, scene: Path | str, out: Path, *extra: str) -> tuple[int, str, str]:
    capsys.readouterr()
    code = cli.main(["solve", str(scene), "--out", str(out), "--quiet", *extra])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


# ---------------------------------------------------------------------------------------------- in-process


@pytest.mark.parametrize("assignments, needles", [c[1:] for c in SET_CASES], ids=[c[0] for c in SET_CASES])
def test_bad_set_value(capsys, tiny, previous, assignments, needles):
    args = [a for assignment in assignments for a in ("--set", assignment)]
    code, _, err = _solve(capsys, tiny, previous.dir, *args)
    assert code == cli.EXIT_INPUT == 2
    _check_one_line_error(err, *needles)
    previous.check_untouched()


@pytest.mark.parametrize("changes, needles", [c[1:] for c in TOML_CASES], ids=[c[0] for c in TOML_CASES])
def test_bad_scene_file(capsys, tmp_path, previous, changes, needles):
    scene = _write(tmp_path / "bad.toml", toml_document(_tiny_with(changes)))
    code, _, err = _solve(capsys, scene, previous.dir)
    assert code == 2
    _check_one_line_error(err, *needles)
    previous.check_untouched()


def test_invalid_toml(capsys, tmp_path, previous):
    scene = _write(tmp_path / "broken.toml", INVALID_TOML)
    code, _, err = _solve(capsys, scene, previous.dir)
    assert code == 2
    _check_one_line_error(err, str(scene), "not valid TOML", "line 1")
    previous.check_untouched()


def test_missing_scene_file(capsys, tmp_path, previous):
    scene = tmp_path / "no_such_scene.toml"
    code, _, err = _solve(capsys, scene, previous.dir)
    assert code == 2
    _check_one_line_error(err, "not found", str(scene))
    previous.check_untouched()


def test_scene_path_is_a_folder(capsys, tmp_path, previous):
    folder = tmp_path / "a_folder.toml"
    folder.mkdir()
    code, _, err = _solve(capsys, folder, previous.dir)
    assert code == 2
    _check_one_line_error(err, str(folder))
    previous.check_untouched()


def test_out_is_a_file(capsys, tiny, tmp_path):
    out = _write(tmp_path / "not_a_folder", "keep me\n")
    code, _, err = _solve(capsys, tiny, out)
    assert code == 2
    _check_one_line_error(err, "--out", str(out))
    assert out.read_text() == "keep me\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["not_a_folder", "tiny.toml"]


def test_bad_petsc_flag(capsys, tiny, previous):
    code, _, err = _solve(capsys, tiny, previous.dir, "--petsc", "snes_monitor")
    assert code == 2
    _check_one_line_error(err, "--petsc", "snes_monitor")
    previous.check_untouched()


_NUMBER = r"\d\.\d{3}e[+-]\d{2}"


def _check_newton_message(err: str) -> None:
    line = _check_one_line_error(err, "Newton failed", "continuation stage 1", "DIVERGED_MAX_IT",
                                 "after 1 iterations", "0 step cuts", "residuals [")
    # the stage names its regularisation (Omega_0 * regularisation_start = 0.16 1/s) ...
    assert re.search(r"regularisation 1\.600e-01 1/s", line), line
    # ... and the residual history: the initial residual and one per iteration (max_iterations = 1)
    history = re.search(rf"residuals \[({_NUMBER}(?:, {_NUMBER})*)\]", line)
    assert history, line
    residuals = [float(v) for v in history.group(1).split(", ")]
    assert len(residuals) == 2 and all(r > 0 for r in residuals), residuals
    # and suggests what to change, by key
    assert "solver.continuation_factor" in line and "physics.regularisation_size" in line


def test_newton_failure(capsys, tmp_path, previous):
    scene = _write(tmp_path / "hard.toml", NEWTON_FAILURE)
    code, _, err = _solve(capsys, scene, previous.dir)
    assert code == cli.EXIT_CONVERGENCE == 3
    _check_newton_message(err)
    previous.check_untouched()


def test_failed_write_keeps_previous_result(capsys, tiny, previous, monkeypatch):
    """A solve that converges but fails while writing (disk full) leaves DIR as it was and cleans up."""
    import fem_couette.output.files

    def disk_full(path, data):
        path.write_text("{ half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(fem_couette.output.files, "write_json", disk_full)
    code, _, err = _solve(capsys, tiny, previous.dir)
    assert code == 2
    _check_one_line_error(err, os.strerror(errno.ENOSPC), "results.json")
    previous.check_untouched()


def test_show_with_set(capsys, tiny):
    capsys.readouterr()
    assert cli.main(["show", str(tiny), "--set", "geometry.fill_height=0.1"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    shown = json.loads(captured.out)
    assert shown["scene"]["geometry"]["fill_height"] == 0.1
    assert shown["scene"]["geometry"]["disc_radius"] == 0.09
    assert shown["derived"]["H/R_s"] == pytest.approx(0.1 / 0.09, rel=1e-12)
    assert shown["scene"]["name"] == "tiny"


# ---------------------------------------------------------------------------------------------- subprocess


def _run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fem_couette", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120, env={**os.environ, "PYTHONWARNINGS": "ignore"})


SUBPROCESS_CASES = [
    ("set-disc_radius", None, ["--set", "geometry.disc_radius=-0.1"], 2, ["geometry.disc_radius", "-0.1"]),
    ("toml-unknown-key", toml_document(_tiny_with({"geometry": {"fil_height": 0.1}})), [], 2, ["geometry.fil_height"]),
    ("invalid-toml", INVALID_TOML, [], 2, ["not valid TOML"]),
    ("newton-failure", NEWTON_FAILURE, [], 3, []),
]


@pytest.mark.parametrize("text, extra, expected_code, needles", [c[1:] for c in SUBPROCESS_CASES],
                         ids=[c[0] for c in SUBPROCESS_CASES])
def test_subprocess(tmp_path, previous, text, extra, expected_code, needles):
    scene = _write(tmp_path / "scene.toml", TINY if text is None else text)
    proc = _run_cli("solve", str(scene), "--out", str(previous.dir), "--quiet", *extra, cwd=tmp_path)
    assert proc.returncode == expected_code, proc.stderr
    # the whole stderr of the process, including anything PETSc or Python print at the C level
    _check_one_line_error(proc.stderr, *needles)
    if expected_code == 3:
        _check_newton_message(proc.stderr)
    previous.check_untouched()


def test_subprocess_missing_scene(tmp_path):
    proc = _run_cli("show", "missing.toml", cwd=tmp_path)
    assert proc.returncode == 2
    _check_one_line_error(proc.stderr, "not found", "missing.toml")
    assert proc.stdout == ""


# ------------------------------------------------------------ regressions of bugs found by these tests


def test_name_of_wrong_type(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a fix that accepted the name would write runs/<name> here
    scene = _write(tmp_path / "named.toml", "name = 5\n" + TINY)
    capsys.readouterr()
    code = cli.main(["solve", str(scene), "--quiet"])  # no --out: the name picks runs/<name>
    assert code == 2
    _check_one_line_error(capsys.readouterr().err, "name", "5")


def test_scene_file_not_utf8(capsys, tmp_path):
    scene = tmp_path / "latin1.toml"
    scene.write_bytes(b"[geometry]\nfill_height = 0.1 # \xff\n")
    capsys.readouterr()
    code = cli.main(["show", str(scene)])
    assert code == 2
    _check_one_line_error(capsys.readouterr().err, str(scene))


def test_unknown_petsc_type(tmp_path, previous):
    # In a subprocess: dolfinx's NonlinearProblem leaves its options prefix pushed when setFromOptions raises,
    # and every later solve in the same process would silently ignore its PETSc options.
    scene = _write(tmp_path / "scene.toml", TINY)
    proc = _run_cli("solve", str(scene), "--out", str(previous.dir), "--quiet", "--petsc", "-snes_type bogus",
                    cwd=tmp_path)
    previous.check_untouched()
    assert proc.returncode == 2
    _check_one_line_error(proc.stderr, "snes_type", "bogus")


def test_empty_name_does_not_clobber_runs(capsys, tiny, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    other = tmp_path / "runs" / "other_run"
    other.mkdir(parents=True)
    (other / "results.json").write_text("{}\n")
    capsys.readouterr()
    code = cli.main(["solve", str(tiny), "--quiet", "--set", 'name=""'])
    assert (other / "results.json").exists(), "runs/other_run was deleted"
    assert code == 2


@pytest.mark.parametrize("argv", [["bogus"], ["show"], ["show", "x.toml", "-x"], ["solve", "x.toml", "--levels", "2"]])
def test_bad_command_line_is_one_line(argv, tmp_path):
    proc = _run_cli(*argv, cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fem-couette: error:"), proc.stderr


def test_petsc_options_pass_through_as_they_are(tmp_path, tiny):
    """fem-couette solve SCENE -snes_monitor: PETSc's own spelling reaches SNES."""
    proc = _run_cli("solve", str(tiny), "--out", str(tmp_path / "out"), "--quiet", "-snes_monitor", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "SNES Function norm" in proc.stdout
