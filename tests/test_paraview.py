"""solution.xdmf (+ .h5) opens in ParaView: Debian's pvpython reads the mesh, the facet tags and all seven fields.

tests/pvpython_check.py runs inside ParaView's own Python and prints what the reader produced as one line of
JSON; this test runs it on a small solved scene and checks real numbers. ./run installs Debian's paraview in
CI, so there a missing pvpython fails the test instead of skipping it.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import fem_couette
from fem_couette.output.files import write_solution

CHECK = Path(__file__).with_name("pvpython_check.py")
CELLS = [16, 8]
FIELDS = {"Omega", "u_theta", "strain_rate", "inertial_number", "mu", "eta", "pressure"}

pytestmark = pytest.mark.skipif(
    shutil.which("pvpython") is None and os.environ.get("CI") != "true",
    reason="ParaView's pvpython is not installed (./run installs it in CI)",
)


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    scene = fem_couette.load_scene(None, {"mesh.kind": "uniform", "mesh.cells": CELLS, "solver.degree": 1,
                                          "physics.regularisation_size": 1e-2})
    sol = fem_couette.solve(scene)
    out = tmp_path_factory.mktemp("paraview") / "out"
    write_solution(sol, out)
    return scene, out / "solution.xdmf"


def _clean_environment() -> dict:
    """pvpython is Debian's Python 3.11 with its own OpenMPI: nothing of this venv may leak into it."""
    venv_bin = str(Path(sys.executable).parent)
    path = [p for p in os.environ.get("PATH", "/usr/bin:/bin").split(os.pathsep) if p and p != venv_bin]
    env = {"PATH": os.pathsep.join(path), "LANG": "C.UTF-8"}
    for name in ("HOME", "TMPDIR"):
        if name in os.environ:
            env[name] = os.environ[name]
    return env


def _pvpython(xdmf: Path, reader: str) -> dict:
    pvpython = shutil.which("pvpython", path=_clean_environment()["PATH"])
    assert pvpython, "pvpython is not installed (CI=true: ./run should have installed Debian's paraview)"
    done = subprocess.run([pvpython, str(CHECK), str(xdmf.absolute()), reader], env=_clean_environment(),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"pvpython exited {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    assert len(lines) == 1, done.stdout
    return json.loads(lines[0])


@pytest.mark.parametrize("reader", ["Xdmf3ReaderT", "Xdmf3ReaderS"])
def test_every_field_is_in_one_dataset(solved, reader):
    """A Calculator on Omega and the pressure needs them on one dataset: the fields come as one block (the
    boundaries are a second one), not one block per field as DOLFINx writes them."""
    _, xdmf = solved
    seen = _pvpython(xdmf, reader)
    carriers = [b for b in seen["blocks"] if b["point_arrays"]]
    assert len(carriers) == 1 and set(carriers[0]["point_arrays"]) == FIELDS, seen["blocks"]
    assert len(seen["blocks"]) == 2


@pytest.mark.parametrize("reader", ["Xdmf3ReaderT", "Xdmf3ReaderS"])
def test_solution_opens_in_paraview(solved, reader):
    scene, xdmf = solved
    seen = _pvpython(xdmf, reader)
    vertices, triangles = (CELLS[0] + 1) * (CELLS[1] + 1), 2 * CELLS[0] * CELLS[1]

    assert seen["reader"] == reader and "error" not in seen
    assert FIELDS <= set(seen["point_arrays"]), seen["point_arrays"]
    assert "boundaries" in seen["cell_arrays"]
    assert (seen["points"], seen["cells"]) == (vertices, triangles) == (153, 256)
    # one block per grid (mesh, boundaries, the seven functions), each on the same 153 vertices
    carriers = [b for b in seen["blocks"] if b["point_arrays"]]
    assert sorted(n for b in carriers for n in b["point_arrays"]) == sorted(FIELDS)
    assert all(b["points"] == vertices and b["cells"] == triangles for b in carriers)
    tags = [b for b in seen["blocks"] if "boundaries" in b["cell_arrays"]]
    assert len(tags) == 1 and tags[0]["cells"] == 2 * (CELLS[0] + CELLS[1])  # the facets on the boundary

    # The .h5 holds float64; ParaView must read it as such (the XDMF must say Precision="8", Xdmf's default is 4)
    assert {seen["types"][n] for n in FIELDS} == {"vtkTypeFloat64Array"}, (
        "ParaView read the fields at single precision: solution.xdmf's float DataItems lack Precision=\"8\"",
        seen["types"])

    # Dirichlet values are exact at the nodes: Omega from the still wall/ring (0) to the disc's rate
    lo, hi = seen["ranges"]["Omega"]
    assert abs(lo) <= 1e-12 and abs(hi - scene.drive.disc_angular_velocity) <= 1e-12, (lo, hi)
    assert scene.drive.disc_angular_velocity == 0.16
    # hydrostatic pressure: 0 at the free surface, phi rho_s g H at the bottom
    bottom = (scene.material.volume_fraction * scene.material.grain_density * scene.drive.gravity
              * scene.geometry.fill_height)
    assert bottom == pytest.approx(0.6 * 2450 * 9.81 * 0.06325, rel=1e-15)
    lo, hi = seen["ranges"]["pressure"]
    assert lo == 0 and abs(hi - bottom) <= 1e-9 * bottom, (lo, hi, bottom)
    # every field finite everywhere, the free surface (P = 0, I -> infinity) and the axis included
    assert all(seen["nonfinite"].get(n, 0) == 0 for n in FIELDS), seen["nonfinite"]
    # mu_s + (mu_2 - mu_s) * 1 where P = 0 is mu_2 only to round-off, as mu_s is at rest
    assert seen["ranges"]["mu"][0] >= scene.material.mu_s - 1e-12
    assert seen["ranges"]["mu"][1] <= scene.material.mu_2 + 1e-12


def test_spinup_series_plays_in_paraview(tmp_path):
    """fem-couette spinup writes an XDMF time series that ParaView steps through, and a history CSV."""
    import csv

    sets = ["mesh.kind=\"uniform\"", "mesh.cells=[16, 8]", "solver.degree=1", "physics.regularisation_size=1e-2",
            "spinup.output_every=4"]
    command = [sys.executable, "-m", "fem_couette", "spinup", "demos/scenes/paper_open.toml", "--out",
               str(tmp_path / "spin"), "--quiet", *[f"--set={s}" for s in sets]]
    subprocess.run(command, check=True, timeout=600, cwd=Path(__file__).resolve().parents[1])
    history = list(csv.DictReader(open(tmp_path / "spin" / "history.csv")))
    results = json.loads((tmp_path / "spin" / "results.json").read_text())
    assert results["spinup"]["steady"] and results["spinup"]["accepted_steps"] == len(history)
    seen = _pvpython(tmp_path / "spin" / "spinup.xdmf", "Xdmf3ReaderT")
    frames = len(history) // 4 + (len(history) % 4 > 0)  # every 4th accepted step, and the final state
    assert len(seen["timesteps"]) == frames
    assert seen["timesteps"][-1] == pytest.approx(float(history[-1]["t"]), rel=1e-12)
    lo, hi = seen["ranges"]["Omega"]
    assert abs(lo) <= 1e-12 and abs(hi - 0.16) <= 1e-12
