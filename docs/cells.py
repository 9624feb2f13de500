"""The pictures of docs/cells.md: each shipped cell's radial section, mesh and named boundaries.

    python docs/cells.py      # -> docs/cell_jop.png, docs/cell_fenistein.png, docs/cell_annular.png

The meshes are the scenes' own, coarsened (graded sizes x 4, the annulus 20 x 10) so that the cells show.
"""

from pathlib import Path

import fem_couette
from fem_couette.discretisation.mesh import build_mesh
from fem_couette.model.scene import replace, scale_mesh_sizes
from fem_couette.output.plots import cell_section

HERE = Path(__file__).resolve().parent
SCENES = HERE.parent / "demos" / "scenes"
CELLS = {  # picture: (scene file, title, coarsening)
    "cell_jop.png": ("paper_open.toml", "Jop's split-bottom cell (paper_*.toml)", {}),
    "cell_fenistein.png": ("fenistein2004.toml", "Fenistein & van Hecke's cell (fenistein2004.toml)", {}),
    "cell_annular.png": ("annular_shear.toml", "annular shear, frictionless bottom (annular_shear.toml)",
                         {"mesh.cells": [20, 10]}),
}


def draw(folder: Path = HERE) -> list[Path]:
    """Every picture of CELLS into ``folder``."""
    paths = []
    for name, (scene_file, title, changes) in CELLS.items():
        scene = fem_couette.load_scene(SCENES / scene_file, changes)
        if scene.mesh.kind == "graded":
            scene = scale_mesh_sizes(scene, 4.0)
        paths.append(cell_section(build_mesh(replace(scene)), scene, folder / name, title))
    return paths


if __name__ == "__main__":
    for path in draw():
        print(path)
