"""Convergence machinery: Richardson extrapolation, cross-mesh field errors, and the converge command."""

import json

import numpy as np
import pytest

from fem_couette import cli
from fem_couette._backend import MPI, dolfinx
from fem_couette.studies.convergence import field_errors, parse_range, richardson


@pytest.mark.parametrize("order", [1.0, 2.0, 3.0])
def test_richardson_recovers_order_and_limit(order):
    values = [0.7 + 0.3 * 2.0 ** (-order * k) for k in range(4)]
    rich = richardson(values)
    assert rich["asymptotic"] and rich["order"] == pytest.approx(order, rel=1e-12)
    assert rich["extrapolated"] == pytest.approx(0.7, abs=1e-14)
    assert rich["error_finest"] == pytest.approx(values[-1] - 0.7, rel=1e-10)
    assert rich["error_extrapolated"] == pytest.approx(0, abs=1e-14)  # two triples agree exactly


def test_richardson_refuses_a_non_asymptotic_sequence():
    rich = richardson([1.0, 1.2, 1.1])  # differences change sign
    assert not rich["asymptotic"] and rich["order"] is None
    assert rich["error_finest"] == pytest.approx(0.2)


def test_field_error_across_non_matching_meshes_is_exact_for_linears():
    """P1 reproduces linear fields on any mesh: the transfer between two unrelated meshes loses nothing."""
    def linear(n, diagonal):
        mesh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, n, n + 1, diagonal=diagonal)
        V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
        f = dolfinx.fem.Function(V)
        f.interpolate(lambda x: 1 + 2 * x[0] + 3 * x[1])
        return f
    coarse, fine = linear(5, dolfinx.mesh.DiagonalType.left), linear(13, dolfinx.mesh.DiagonalType.right)
    errors = field_errors(coarse, fine, 4)
    assert errors["L2"] < 1e-13 and errors["H1_semi"] < 1e-12


def test_parse_range():
    assert parse_range("1e-2:1e-6") == pytest.approx([1e-2, 1e-3, 1e-4, 1e-5, 1e-6])
    assert parse_range("1e-2,1e-4") == [1e-2, 1e-4]


def test_converge_command(tmp_path):
    out = tmp_path / "conv"
    code = cli.main(["converge", "demos/scenes/paper_open.toml", "--degrees", "1", "--levels", "3", "--quiet",
                     "--regularisation", "1e-3:1e-4", "--adaptive", "2", "--out", str(out),
                     "--set", "mesh.size=16", "--set", "mesh.disc_edge_size=2", "--set", "mesh.band_size=8",
                     "--set", "mesh.surface_size=8", "--set", "physics.centripetal_pressure=false"])
    assert code == 0
    data = json.loads((out / "convergence.json").read_text())
    rows = [r for r in data["rows"] if r["method"] == "h"]
    adaptive = [r for r in data["rows"] if r["method"] == "adaptive"]
    assert [r["level"] for r in rows] == [0, 1, 2] and [r["level"] for r in adaptive] == [0, 1, 2]
    assert adaptive[0]["dofs"] == rows[0]["dofs"]  # the adaptive loop starts from the coarsest mesh
    assert adaptive[2]["estimate"] < adaptive[1]["estimate"] < adaptive[0]["estimate"]
    assert adaptive[2]["field_L2"] > 0 and (out / "adapted_meshes.png").exists()
    assert rows[0]["dofs"] < rows[1]["dofs"] < rows[2]["dofs"]
    # h halves: the dofs grow about fourfold per level
    assert 2.5 < rows[2]["dofs"] / rows[1]["dofs"] < 5.5
    assert rows[0]["field_L2"] > rows[1]["field_L2"] > 0  # the field converges to the finest one
    # on these coarse meshes the band centre is not in the asymptotic range (it is not monotone): the study
    # must say so and fall back to the finest solve with the largest difference as its error
    centre = [r["surface_centre"] for r in rows]
    ref = data["reference"]["surface_centre"]
    if data["richardson"]["1"]["surface_centre"]["asymptotic"]:
        assert ref["source"] == "P1 Richardson"
    else:
        assert ref["source"] == "P1 finest solve" and ref["value"] == centre[-1]
        assert ref["error"] == pytest.approx(max(abs(centre[2] - centre[1]), abs(centre[1] - centre[0])))
    assert [r["regularisation_size"] for r in data["regularisation"]] == pytest.approx([1e-3, 1e-4])
    assert (out / "convergence.csv").exists() and (out / "convergence.png").exists()
    assert np.isfinite(data["reference"]["torque"]["value"])
