"""The documentation builds with MkDocs, warnings as errors (strict), and its generated parts are current."""

import subprocess
import sys
from pathlib import Path

from fem_couette import cli
from fem_couette.analysis.quantities import NAMES, units_table
from fem_couette.model.scene import key_table

ROOT = Path(__file__).resolve().parents[1]


def test_docs_build_strict(tmp_path):
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "-f",
                           str(ROOT / "mkdocs.yml"), "-d", str(tmp_path / "site")], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    scenes = (tmp_path / "site" / "scenes" / "index.html").read_text()
    assert "geometry.fill_height" in scenes and "spinup.output_every" in scenes  # the generated key table
    assert "130" in (tmp_path / "site" / "cli" / "index.html").read_text()  # the exit codes


def test_generated_tables_cover_everything():
    """Every scene key and every quantity of interest is in its table; every exit code is documented."""
    import dataclasses

    from fem_couette.model.scene import _SECTION_CLASSES

    table = key_table()
    for section, cls in _SECTION_CLASSES.items():
        for f in dataclasses.fields(cls):
            assert f"`{section}.{f.name}`" in table
            assert f.metadata.get("doc"), f"{section}.{f.name} has no meaning in its metadata"
    units = units_table()
    assert all(f"`{name}`" in units for name in NAMES)
    assert {0, 1, 2, 3, 130, 143} == set(cli.EXIT_CODES)


def test_readme_is_short_and_links_the_docs():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    assert "docs/" in readme
