"""Property-based tests (hypothesis) of everything that runs before a solve: the scene loader and validator,
the command line's ``show`` and its refusal of bad input, and the atomic output folder.

No test here reaches a solve: ``solve``/``spinup`` are only run on scenes that ``load_scene`` refuses (checked
first), with the solvers replaced by a tripwire.

The five bugs these properties found (BUG 1 to 5: ints beyond 64 bits or 4300 digits, line breaks in keys,
derived numbers that overflow or divide by an underflowed zero, dates in petsc_options) are fixed; the
regression tests at the end of this file pin each of them, and the strategies generate those inputs again.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import io
import json
import math
import os
import sys
import tempfile
import tomllib
from pathlib import Path
from unittest import mock

import pytest
from conftest import toml_document, toml_value
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

import fem_couette
import fem_couette.solvers.steady
import fem_couette.solvers.transient
from fem_couette import cli
from fem_couette.model import scene
from fem_couette.model.scene import SceneError
from fem_couette.output import folders


def _settings(n: int):
    # database=None: no .hypothesis/ folder in the repository (it is not git-ignored)
    return settings(max_examples=n, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


# ------------------------------------------------------------------------------------------- the scene's keys

SECTIONS = {f.name: f.default_factory() for f in dataclasses.fields(scene.Scene) if f.name != "name"}
DEFAULTS = {f"{section}.{f.name}": getattr(obj, f.name)
            for section, obj in SECTIONS.items() for f in dataclasses.fields(obj)}
REAL_KEYS = sorted({key.split(".")[1] for key in DEFAULTS})

LINE_BREAKS = "\n\r\v\f\x1c\x1d\x1e\x85\u2028\u2029"  # what str.splitlines splits at

# Magnitudes of the numbers fed to `show`: every float there is (BUG 4 was an overflow at these ends).
TINY, BIG = 5e-324, sys.float_info.max
MAX_INT = 2**63 - 1


# ------------------------------------------------------------------------------------------- strategies

def _text(**kw):
    return st.text(st.characters(exclude_categories=("Cs",)), **kw)


def _key_text(max_size=12):
    """Garbage keys, line breaks included (BUG 3: the error line quoted keys raw)."""
    chars = st.characters(exclude_categories=("Cs",))
    return st.text(chars, max_size=max_size)


# beyond 64 bits too (BUG 1); not 10**5000 (BUG 2): hypothesis itself cannot repr it, a regression test has it
any_int = st.one_of(st.integers(-(2**63), MAX_INT),
                    st.sampled_from([2**63, -(2**63) - 1, 2**1024, 10**400, -(10**400)]))

any_float = st.floats(allow_nan=True, allow_infinity=True)  # everything; from_dict copes with all of it
special_floats = st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf])


def num(lo=None, hi=None, lo_open=False, hi_open=False, nonzero=False):
    """Numbers in [lo, hi] (None: unbounded; ends open on request; 0 left out if nonzero): floats of
    magnitude in [TINY, BIG] or 0, and the integers (up to 10**6 in magnitude) in the range."""
    lo_v, hi_v = -math.inf if lo is None else lo, math.inf if hi is None else hi
    parts = []
    a, b = max(lo_v, TINY), min(hi_v, BIG)
    if a <= b:
        parts.append(st.floats(a, b, exclude_min=lo_open and a == lo_v, exclude_max=hi_open and b == hi_v))
    a, b = max(lo_v, -BIG), min(hi_v, -TINY)
    if a <= b:
        parts.append(st.floats(a, b, exclude_min=lo_open and a == lo_v, exclude_max=hi_open and b == hi_v))
    if (lo_v < 0 or (lo_v == 0 and not lo_open)) and (hi_v > 0 or (hi_v == 0 and not hi_open)) and not nonzero:
        parts.append(st.just(0.0))
    # the smallest and largest integers inside
    ilo = -(10**6) if lo_v == -math.inf else math.floor(lo_v) + 1 if lo_open else math.ceil(lo_v)
    ihi = 10**6 if hi_v == math.inf else math.ceil(hi_v) - 1 if hi_open else math.floor(hi_v)
    ilo, ihi = max(ilo, -(10**6)), min(ihi, 10**6)
    if ilo <= ihi:
        ints = st.integers(ilo, ihi)
        parts.append(ints.filter(lambda i: i != 0) if nonzero and ilo <= 0 <= ihi else ints)
    return st.one_of(parts)


positive = num(0, None, lo_open=True)
MU_S, MU_2 = DEFAULTS["material.mu_s"], DEFAULTS["material.mu_2"]
REG_SIZE, REG_START = DEFAULTS["physics.regularisation_size"], DEFAULTS["solver.regularisation_start"]
MAX_STEP, INITIAL_STEP = DEFAULTS["spinup.max_step"], DEFAULTS["spinup.initial_step"]

bare_keys = st.from_regex(r"[A-Za-z0-9_-]{1,12}", fullmatch=True)
# valid PETSc option values: strings, booleans, 64-bit integers, finite numbers (dates, nan: BUG 5 regressions)
petsc_values = st.one_of(st.text(max_size=10), st.booleans(), st.integers(-(2**63), MAX_INT), num())
plain_names = _text(min_size=1, max_size=20).filter(
    lambda s: s not in (".", "..") and not set(s) & set("/\\\0"))

# A value that each key accepts on the default scene (so that `--set KEY=VALUE` alone must be accepted).
VALID = {
    "geometry.disc_radius": num(0, DEFAULTS["geometry.outer_radius"], lo_open=True, hi_open=True),
    "geometry.outer_radius": num(DEFAULTS["geometry.disc_radius"], None, lo_open=True),
    "geometry.fill_height": positive,
    "geometry.inner_radius": num(0, DEFAULTS["geometry.disc_radius"], hi_open=True),
    "geometry.bottom": st.just("split"),  # alone, a frictionless bottom leaves nothing turning: refused
    "material.grain_diameter": positive,
    "material.grain_density": positive,
    "material.volume_fraction": num(0, 1, lo_open=True),
    "material.mu_s": num(0, MU_2, lo_open=True, hi_open=True),
    "material.mu_2": num(MU_S, None, lo_open=True),
    "material.I_0": positive,
    "material.rheology": st.sampled_from(scene.RHEOLOGIES),
    "material.nonlocal_amplitude": positive,
    "material.b": num(0),
    "drive.disc_angular_velocity": num(nonzero=True),
    "drive.ring_angular_velocity": num(),
    "drive.wall_angular_velocity": num(),
    "drive.inner_wall_angular_velocity": st.just(0.0),  # alone, no inner cylinder to turn: refused
    "drive.gravity": positive,
    "physics.centripetal_pressure": st.booleans(),
    "physics.regularisation": st.sampled_from(scene.REGULARISATIONS),
    "physics.regularisation_size": num(0, REG_START, lo_open=True),
    "physics.surface_pressure": num(0),
    "physics.fluidity_smoothing": positive,
    "mesh.kind": st.sampled_from(scene.MESH_KINDS),
    **{f"mesh.{k}": positive for k in ("size", "disc_edge_size", "disc_edge_zone", "band_size", "band_zone",
                                        "surface_size", "surface_zone")},
    "mesh.band_guide": st.sampled_from(scene.BAND_GUIDES),
    "mesh.guide_coarsening": num(1, None),
    "mesh.cells": st.lists(st.integers(1, MAX_INT), min_size=2, max_size=2),
    "mesh.file": st.just(""),  # a file must exist: tests/test_cells.py
    "solver.degree": st.sampled_from([1, 2, 3]),
    "solver.fluidity_degree": st.sampled_from([0, 1, 2, 3]),
    "solver.quadrature_degree": st.integers(0, MAX_INT),
    "solver.regularisation_start": num(REG_SIZE, None),
    "solver.start_at_target": st.booleans(),
    "solver.continuation_factor": num(0, 1, lo_open=True, hi_open=True),
    "solver.easy_iterations": st.integers(1, MAX_INT),
    "solver.max_cuts": st.integers(0, MAX_INT),
    "solver.torque_tolerance": positive,
    "solver.max_iterations": st.integers(1, MAX_INT),
    "solver.newton": st.sampled_from(scene.NEWTON_KINDS),
    "solver.petsc_options": st.dictionaries(bare_keys, petsc_values, max_size=3),
    "solver.error_bars": st.booleans(),
    "solver.error_estimate": st.sampled_from(scene.ERROR_ESTIMATES),
    "solver.tolerances": st.dictionaries(st.sampled_from(scene.ERROR_BAR_QUANTITIES), positive, max_size=3),
    "solver.max_cells": st.integers(1, MAX_INT),
    "solver.time_budget": positive,
    "spinup.ramp_time": num(0),
    "spinup.initial_step": num(0, MAX_STEP, lo_open=True),
    "spinup.max_step": num(INITIAL_STEP, None),
    "spinup.time_tolerance": positive,
    "spinup.steady_tolerance": positive,
    "spinup.end_time": positive,
    "spinup.max_steps": st.integers(1, MAX_INT),
    "spinup.output_every": st.integers(1, MAX_INT),
}

# ---- anything (from_dict's input): Python values of every kind, nested
leaves = st.one_of(st.none(), st.booleans(), any_int, any_float, _text(max_size=10), st.dates(), st.datetimes())
anything = st.recursive(leaves, lambda inner: st.one_of(
    st.lists(inner, max_size=3),
    st.dictionaries(st.one_of(st.sampled_from(REAL_KEYS), _key_text()), inner, max_size=3)), max_leaves=8)

# ---- what TOML can spell (for the text properties): no None
toml_floats = st.one_of(num(), special_floats)
toml_leaves = st.one_of(st.booleans(), any_int, toml_floats, _text(max_size=10), st.dates())
toml_values = st.recursive(toml_leaves, lambda inner: st.one_of(
    st.lists(inner, max_size=3), st.dictionaries(st.one_of(bare_keys, _key_text()), inner, max_size=3)),
    max_leaves=6)


def _key_values(section: str, values_for_garbage):
    """A section's keys, each given either a value it accepts or anything."""
    keys = [k for k in DEFAULTS if k.startswith(section + ".")]
    return st.fixed_dictionaries({}, optional={
        k.split(".")[1]: st.one_of(VALID[k], VALID[k], values_for_garbage) for k in keys})


def _structured(values, names):
    """Scene dicts with real sections and keys, mostly plausible values, now and then a garbage key."""
    def section(name):
        return st.tuples(_key_values(name, values),
                         st.one_of(st.just({}), st.just({}), st.dictionaries(_key_text(), values, max_size=1))
                         ).map(lambda kv: {**kv[0], **kv[1]})
    return st.fixed_dictionaries({}, optional={"name": names, **{s: section(s) for s in SECTIONS}})


scene_dicts = st.one_of(
    _structured(anything, st.one_of(plain_names, anything)),
    st.dictionaries(st.one_of(st.sampled_from([*SECTIONS, "name"]), _key_text()), anything, max_size=4),
    anything,
)


# ------------------------------------------------------------------------------------------- TOML spelling

# ------------------------------------------------------------------------------------------- helpers

def _same(a, b) -> bool:
    """Equal, with nan equal to nan and a float never equal to an int."""
    if isinstance(a, float) or isinstance(b, float):
        return type(a) is type(b) and (a == b or (math.isnan(a) and math.isnan(b)))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


def _expected(key: str, value):
    """What a scene holds for ``value`` given to ``key`` (ints are taken for floats)."""
    return float(value) if isinstance(DEFAULTS[key], float) else value


def _check_taken_over(data: dict, resolved: dict) -> None:
    """Every real key given in ``data`` holds its value in the resolved scene (a Scene.to_dict() or `show`)."""
    for section, values in data.items():
        if section == "name":
            continue
        for key, value in values.items():
            expect = _expected(f"{section}.{key}", value)
            assert _same(resolved[section][key], expect), (section, key, resolved[section][key], expect)


def _check_one_line_error(err: str) -> str:
    assert "Traceback" not in err, err
    lines = err.splitlines()
    assert len(lines) == 1, f"expected exactly one line on stderr, got {len(lines)}:\n{err}"
    assert lines[0].startswith("fem-couette: error:"), lines[0]
    return lines[0]


def _main(argv: list[str]) -> tuple[int, str, str]:
    """cli.main in-process: (exit code, stdout, stderr); argparse's SystemExit is a failure here."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli.main(argv)
        except SystemExit as exc:  # pragma: no cover - a failure
            raise AssertionError(f"SystemExit({exc.code}) from {argv!r}: {err.getvalue()!r}") from None
    return code, out.getvalue(), err.getvalue()


def _check_show(code: int, out: str, err: str) -> dict | None:
    """show's contract: 0 with the scene as JSON and nothing on stderr, or 2 with one error line."""
    assert code in (0, 2), (code, err)
    event(f"exit {code}")
    if code == 0:
        assert err == "", err
        shown = json.loads(out)
        assert set(shown) == {"scene", "derived"}
        return shown
    assert out == "", out
    _check_one_line_error(err)
    return None


def _set_args(assignments: list[str]) -> list[str]:
    # "--set -x" is an option to argparse (a two-line usage error); "--set=-x" is a value
    return [a for s in assignments for a in (("--set", s) if not s.startswith("-") else (f"--set={s}",))]


def _listing(root: Path) -> dict[str, bytes | None]:
    """Every folder (None) and file (its bytes) under root."""
    found = {}
    for dirpath, _dirnames, filenames in os.walk(root):
        rel = Path(dirpath).relative_to(root)
        found[f"{rel}/"] = None
        for name in filenames:
            found[str(rel / name)] = (Path(dirpath) / name).read_bytes()
    return found


file_names = _text(min_size=1, max_size=8).filter(lambda s: s not in (".", "..") and not set(s) & set("/\0"))
trees = st.dictionaries(file_names, st.recursive(
    st.binary(max_size=64), lambda inner: st.dictionaries(file_names, inner, max_size=3), max_leaves=6),
    max_size=4)


def _write_tree(root: Path, tree: dict) -> None:
    root.mkdir(parents=True, exist_ok=True)
    for name, content in tree.items():
        if isinstance(content, dict):
            _write_tree(root / name, content)
        else:
            (root / name).write_bytes(content)


def _tree_of(root: Path) -> dict:
    return {p.name: _tree_of(p) if p.is_dir() else p.read_bytes() for p in root.iterdir()}


# ------------------------------------------------------------------------------------------- 1. from_dict

@_settings(300)
@given(data=scene_dicts)
def test_from_dict_accepts_valid_or_raises_scene_error(data):
    """Anything: a Scene that validates, round-trips through to_dict and holds what was given, or SceneError."""
    before = copy.deepcopy(data)
    try:
        sc = scene.from_dict(data)
    except SceneError as err:
        assert str(err)
        event("refused")
        return
    finally:
        assert _same(data, before), "from_dict changed its input"
    event("accepted")
    scene.validate(sc)
    assert scene.from_dict(sc.to_dict()) == sc
    resolved = sc.to_dict()
    _check_taken_over(data, resolved)
    assert resolved["name"] == data.get("name", "scene")
    for key, default in DEFAULTS.items():  # types are the defaults' (no int in a float, no bool in an int)
        section, name = key.split(".")
        assert type(getattr(getattr(sc, section), name)) is type(default), key
        if name not in data.get(section, {}):
            assert _same(resolved[section][name], default), key


def test_valid_strategies_cover_every_key():
    assert set(VALID) == set(DEFAULTS)


@_settings(150)
@given(key=st.sampled_from(sorted(VALID)), data=st.data())
def test_each_valid_value_is_accepted(key, data):
    """A value from VALID, alone on the default scene, is accepted and held (VALID is what the other tests trust)."""
    value = data.draw(VALID[key])
    section, name = key.split(".")
    sc = scene.from_dict({section: {name: value}})
    assert _same(getattr(getattr(sc, section), name), _expected(key, value))


# ------------------------------------------------------------------------------------------- 2. show SCENE.toml

mutation_chars = st.one_of(st.sampled_from(list("[]{}=\"'.,#\n \t\\0123456789-+eE_.ntrufalsi")),
                           st.characters(exclude_categories=("Cs",)))
mutations = st.lists(st.tuples(st.sampled_from("idr"), st.integers(0, 10**6), mutation_chars), max_size=4)


def _mutate(text: str, edits) -> str:
    for op, pos, char in edits:
        pos = pos % (len(text) + 1)
        if op == "i":
            text = text[:pos] + char + text[pos:]
        elif op == "d":
            text = text[:pos] + text[pos + 1:]
        else:
            text = text[:pos] + char + text[pos + 1:]
    return text


scene_files = st.one_of(
    st.tuples(_structured(toml_values, st.one_of(plain_names, toml_values)), mutations).map(
        lambda dm: _mutate(toml_document(dm[0]), dm[1]).encode()),
    st.tuples(_structured(toml_values, plain_names), st.just([])).map(lambda dm: toml_document(dm[0]).encode()),
    _text(max_size=80).map(str.encode),
    st.binary(max_size=80),
)


@_settings(150)
@given(content=scene_files)
def test_show_scene_file(content):
    """`show FILE` for any bytes: exit 0 with the resolved scene, or 2 with one error line; never a traceback."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scene.toml"
        path.write_bytes(content)
        try:  # what the scene reader will see (read_text: universal newlines)
            parsed = tomllib.loads(path.read_text())
        except (UnicodeDecodeError, tomllib.TOMLDecodeError):
            parsed = None
        except ValueError:  # BUG 2: an integer of over 4300 digits
            parsed = None
        shown = _check_show(*_main(["show", str(path)]))
    if shown is not None:
        assert parsed is not None
        assert shown["scene"]["name"] == parsed.pop("name", "scene")
        _check_taken_over(parsed, shown["scene"])


# ------------------------------------------------------------------------------------------- 3. show --set

real_dotted = st.sampled_from(sorted(DEFAULTS) + ["name"])
valid_assignment = st.one_of(
    st.sampled_from(sorted(VALID)).flatmap(lambda k: st.tuples(st.just(k), VALID[k])),
    st.tuples(st.just("name"), plain_names),
).map(lambda kv: (f"{kv[0]}={toml_value(kv[1])}", kv[0], kv[1]))
petsc_assignment = st.tuples(bare_keys, petsc_values).map(
    lambda kv: (f"solver.petsc_options.{kv[0]}={toml_value(kv[1])}", *kv))
random_assignment = st.one_of(
    st.tuples(st.one_of(real_dotted, _key_text(20), st.lists(_key_text(6), max_size=3).map(".".join)),
              st.one_of(toml_values.map(toml_value), _text(max_size=20)),
              st.sampled_from(["=", " = ", "=="])).map(lambda t: t[0] + t[2] + t[1]),
    _text(max_size=30),
)


def _show_with_set(text: str) -> dict:
    """`show` of an empty scene file with one --set, which must be accepted."""
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base.toml"
        base.write_text("")
        shown = _check_show(*_main(["show", str(base), *_set_args([text])]))
    assert shown is not None, f"--set {text!r} was refused"
    return shown


@_settings(150)
@given(assignment=valid_assignment)
def test_show_set_valid_value(assignment):
    """`--set KEY=VALUE` with a value the key accepts: exit 0 and `show` holds exactly that value."""
    text, key, value = assignment
    shown = _show_with_set(text)
    if key == "name":
        assert shown["scene"]["name"] == value
    else:
        section, name = key.split(".")
        assert _same(shown["scene"][section][name], _expected(key, value)), (shown["scene"][section][name], value)
        assert shown["scene"]["name"] == "base"


@_settings(60)
@given(assignment=petsc_assignment)
def test_show_set_petsc_option(assignment):
    text, key, value = assignment
    shown = _show_with_set(text)
    assert _same(shown["scene"]["solver"]["petsc_options"], {key: value})


@_settings(200)
@given(assignments=st.lists(st.one_of(random_assignment, valid_assignment.map(lambda t: t[0])),
                            min_size=1, max_size=3))
def test_show_set_anything(assignments):
    """Any --set strings: exit 0 or 2 with one error line; when accepted, each key holds its last value."""
    for text in assignments:
        try:
            key, value = scene.parse_assignment(text)
        except SceneError:
            continue
        except ValueError:  # BUG 2
            continue
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base.toml"
        base.write_text("")
        shown = _check_show(*_main(["show", str(base), *_set_args(assignments)]))
    if shown is None:
        return
    last = {}
    for text in assignments:
        key, raw = (t.strip() for t in text.split("=", 1))
        last = {k: v for k, v in last.items() if not k.startswith(key + ".")}  # `--set geometry={...}` resets
        last[key] = raw
    for key, raw in last.items():
        if key in DEFAULTS:
            section, name = key.split(".")
            try:
                value = tomllib.loads(f"v = {raw}")["v"]
            except tomllib.TOMLDecodeError:
                value = raw
            expected = _expected(key, value)
            if key == "mesh.file" and isinstance(value, str) and value:  # relative to the scene file
                expected = str(base.parent / Path(value).expanduser())
            assert _same(shown["scene"][section][name], expected), (key, raw)


# ------------------------------------------------------------------------------------------- 4. solve, invalid

POSITIVE_ONLY = [k for k in DEFAULTS if k.split(".")[0] in ("geometry", "material")] + [
    "physics.regularisation_size", "solver.regularisation_start", "solver.torque_tolerance",
    *(f"mesh.{k}" for k in ("size", "disc_edge_size", "disc_edge_zone", "band_size", "band_zone",
                            "surface_size", "surface_zone")),
    *(f"spinup.{k}" for k in ("initial_step", "max_step", "time_tolerance", "steady_tolerance", "end_time"))]
non_positive = st.one_of(num(None, 0), st.sampled_from([0, -0.0, math.nan, math.inf, -math.inf]))
non_finite = st.sampled_from([math.nan, math.inf, -math.inf])


def _one(key, values, needle=None):
    return values.map(lambda v: ({key: v}, needle or key))


def _wrong_type(key):
    default = DEFAULTS[key]
    if isinstance(default, bool):
        wrong = st.one_of(any_int, _text(max_size=5), num())
    elif isinstance(default, float):
        wrong = st.one_of(st.booleans(), _text(max_size=5), st.lists(st.integers(), max_size=2), st.dates())
    elif isinstance(default, int):
        wrong = st.one_of(st.booleans(), num().map(float), _text(max_size=5))
    elif isinstance(default, str):
        wrong = st.one_of(st.booleans(), any_int, num(), st.lists(st.integers(), max_size=2))
    elif isinstance(default, list):
        wrong = st.one_of(_text(max_size=5), any_int, st.lists(st.one_of(st.booleans(), num(1, 9).map(float)),
                                                                  min_size=1, max_size=3))
    else:
        wrong = st.one_of(any_int, _text(max_size=5), st.lists(st.integers(), max_size=2))
    return _one(key, wrong)


def _pair(key_small, key_big, needle, strict=False):
    """key_small >= key_big (> when strict), both positive: what `must be smaller than` refuses."""
    return (st.tuples(num(TINY, BIG / 2), num(1, 1e6, lo_open=strict))
            .map(lambda t: (t[0], min(t[0] * t[1], BIG)))
            .filter(lambda t: t[1] > t[0] or not strict)
            .map(lambda t: ({key_big: t[0], key_small: t[1]}, needle)))


invalid_changes = st.one_of(
    st.sampled_from(POSITIVE_ONLY).flatmap(lambda k: _one(k, non_positive)),
    st.sampled_from([k for k in DEFAULTS if k.startswith("drive.")]).flatmap(lambda k: _one(k, non_finite)),
    _one("drive.disc_angular_velocity", st.sampled_from([0, 0.0, -0.0])),
    _one("drive.gravity", num(None, 0, hi_open=True)),
    _one("drive.gravity", st.sampled_from([0, 0.0]), "drive.gravity = 0.0 with physics.surface_pressure"),
    _one("material.volume_fraction", num(1, None, lo_open=True)),
    _pair("geometry.disc_radius", "geometry.outer_radius", "geometry.disc_radius"),
    _pair("material.mu_s", "material.mu_2", "material.mu_2"),
    _pair("spinup.initial_step", "spinup.max_step", "spinup.initial_step", strict=True),
    _one("physics.regularisation", _text(max_size=8).filter(lambda s: s not in scene.REGULARISATIONS)),
    _one("physics.surface_pressure", st.one_of(num(None, 0, hi_open=True), non_finite)),
    _one("mesh.kind", _text(max_size=8).filter(lambda s: s not in scene.MESH_KINDS)),
    _one("mesh.band_guide", _text(max_size=8).filter(lambda s: s not in scene.BAND_GUIDES)),
    _one("mesh.guide_coarsening", st.one_of(num(None, 1, hi_open=True), non_finite)),
    _one("mesh.cells", st.one_of(
        st.lists(st.integers(1, 100), max_size=5).filter(lambda c: len(c) != 2),
        st.tuples(st.integers(-100, 0), st.integers(-100, 100), st.booleans()).map(
            lambda t: [t[0], t[1]] if t[2] else [t[1], t[0]]))),
    _one("solver.degree", any_int.filter(lambda d: d not in (1, 2, 3))),
    _one("solver.fluidity_degree", any_int.filter(lambda d: d not in (0, 1, 2, 3))),
    _one("solver.newton", _text(max_size=12).filter(lambda s: s not in scene.NEWTON_KINDS)),
    _one("solver.error_estimate", _text(max_size=12).filter(lambda s: s not in scene.ERROR_ESTIMATES)),
    st.sampled_from([{"solver.degree": 3}, {"material.rheology": "nonlocal"}]).map(
        lambda c: ({"solver.error_estimate": "enriched", **c}, "solver.error_estimate")),
    _one("solver.quadrature_degree", st.integers(-(2**63), -1)),
    _one("solver.continuation_factor", st.one_of(num(None, 0), num(1, None), non_finite)),
    st.sampled_from(["solver.easy_iterations", "solver.max_iterations", "spinup.max_steps", "spinup.output_every"])
    .flatmap(lambda k: _one(k, st.integers(-(2**63), 0))),
    _one("solver.max_cuts", st.integers(-(2**63), -1)),
    _one("solver.regularisation_start", num(0, REG_SIZE, lo_open=True, hi_open=True)),
    _one("spinup.ramp_time", st.one_of(num(None, 0, hi_open=True), non_finite)),
    st.sampled_from(sorted(DEFAULTS)).flatmap(_wrong_type),
    st.tuples(st.sampled_from(sorted(SECTIONS)),
              # no '=' or '.' and no outer blanks: `--set SECTION.KEY=VALUE` must read the same key back
              _key_text(8).filter(lambda k: k not in REAL_KEYS and not set(k) & set("=.") and k == k.strip()),
              toml_values)
    .map(lambda t: ({f"{t[0]}.{t[1]}": t[2]}, "unknown key")),
    st.tuples(bare_keys.filter(lambda s: s not in SECTIONS and s != "name"), bare_keys, toml_values)
    .map(lambda t: ({f"{t[0]}.{t[1]}": t[2]}, "unknown section")),
    _one("name", st.one_of(st.sampled_from(["", ".", "..", "../escape", "/tmp/escape", "a/b", "a\\b", "a\0b"]),
                           st.tuples(plain_names, st.sampled_from("/\\\0"), plain_names).map("".join),
                           st.booleans(), any_int, st.lists(st.integers(), max_size=2))),
)


def _as_dict(changes: dict) -> dict:
    data = {}
    for key, value in changes.items():
        if key == "name":
            data["name"] = value
        else:
            section, name = key.split(".")
            data.setdefault(section, {})[name] = value
    return data


def _tripwire(*args, **kwargs):
    raise AssertionError("a solve was reached with an invalid scene")


@_settings(120)
@given(change=invalid_changes, via_set=st.booleans(), command=st.sampled_from(["solve", "spinup"]),
       out_mode=st.sampled_from(["out", "out-missing", "default", "default-present"]), previous=trees)
def test_solve_invalid_scene_touches_nothing(change, via_set, command, out_mode, previous):
    """solve/spinup of an invalid scene: exit 2, one error line naming the culprit, and the tmp tree (a previous
    result in DIR included) byte for byte as it was; with no --out, runs/ is not even created."""
    changes, needle = change
    with tempfile.TemporaryDirectory() as tmp_name, contextlib.chdir(tmp_name):
        tmp = Path(tmp_name)
        path = tmp / "scene.toml"
        if via_set:
            path.write_text("")
            sets = [f"{key}={toml_value(value)}" for key, value in changes.items()]
        else:
            path.write_text(toml_document(_as_dict(changes)))
            sets = []
        with pytest.raises(SceneError):  # guard: nothing below may solve
            scene.load_scene(path, sets)
        default_out = Path("runs") / ("scene_spinup" if command == "spinup" else "scene")
        out = {"out": tmp / "DIR", "out-missing": tmp / "new" / "DIR"}.get(out_mode)
        if out_mode == "out":
            _write_tree(out, previous)
        elif out_mode == "default-present":
            _write_tree(tmp / default_out, previous)
        before = _listing(tmp)
        argv = [command, str(path), *_set_args(sets), "--quiet", *(["--out", str(out)] if out else [])]
        with mock.patch.object(fem_couette, "solve", _tripwire), \
                mock.patch.object(fem_couette.solvers.steady, "solve", _tripwire), \
                mock.patch.object(fem_couette.solvers.transient, "spinup", _tripwire):
            code, stdout, err = _main(argv)
        assert code == cli.EXIT_INPUT == 2
        assert stdout == ""
        line = _check_one_line_error(err)
        assert needle.lower() in line.lower(), (needle, line)
        assert _listing(tmp) == before
        if out_mode == "default":
            assert not (tmp / "runs").exists()


# ------------------------------------------------------------------------------------------- 5. output folders

class Boom(Exception):
    pass


class BaseBoom(BaseException):
    pass


def _files_of(tree: dict, prefix: str = "") -> dict[str, bytes]:
    out = {}
    for name, content in tree.items():
        if isinstance(content, dict):
            out.update(_files_of(content, f"{prefix}{name}/"))
        else:
            out[f"{prefix}{name}"] = content
    return out


@_settings(150)
@given(existing=trees, ours=st.sets(st.integers(0, 20), max_size=6), staged=trees, record=st.booleans())
def test_commit_never_touches_a_file_it_does_not_own(existing, ours, staged, record):
    """folders.commit(STAGE, DIR, record, owned): a staged file that would replace one not owned is refused
    before anything moves (DIR as it was); otherwise every file not owned is as it was, every staged file is
    in DIR with its bytes, the record among them, and STAGE is gone."""
    staged = {**staged, "record.json": b'{"files": {}}'} if record else staged
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        target, stage = tmp / "DIR", tmp / "DIR" / ".fem-couette-stage-1-abcdef01"
        _write_tree(target, existing)
        existing_files = sorted(_files_of(existing))
        owned = {existing_files[i % len(existing_files)] for i in ours} if existing_files else set()
        _write_tree(stage, staged)
        staged_files = _files_of(staged)
        before = _listing(target)
        # a staged file whose place in DIR is a folder, or under a name that is a file in DIR, cannot move
        blocked = any((target / n).is_dir() or any((target / Path(n).parents[i]).is_file()
                      for i in range(len(Path(n).parts) - 1)) for n in staged_files)
        assume(not blocked)
        try:
            folders.commit(stage, target, "record.json", owned.__contains__)
        except folders.OutputFolderError:
            assert any((target / n).exists() and n not in owned for n in staged_files)
            assert _listing(target) == before
            return
        except ValueError:
            assert not record
            assert _listing(target) == before
            return
        assert record
        after = _files_of(_tree_of(target))
        for name, data in _files_of(existing).items():
            if name not in owned:
                assert after[name] == data, name
        for name, data in staged_files.items():
            assert after[name] == data, name
        assert not stage.exists()


@_settings(100)
@given(state=st.sampled_from(["missing", "empty", "ours", "theirs"]), depth=st.integers(0, 2), force=st.booleans(),
       others=trees, outcome=st.sampled_from(["commit", None, Boom, BaseBoom, OSError]))
def test_output_folder_keeps_others_files(state, depth, force, others, outcome):
    """OutputFolder over random folders (missing, empty, fem-couette's with a user's files beside, someone
    else's) and bodies (commit, no commit, raising): a folder of someone else's files is refused unless forced;
    no file of others is ever changed or removed; a body that does not commit leaves DIR as it was (a folder
    it created is gone again, its parents too); a commit leaves the result and the marker, nothing else new."""
    assume(state != "theirs" or others)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        target = tmp.joinpath(*[f"p{i}" for i in range(depth)], "DIR")
        _write_tree(tmp / "beside", others)
        if state != "missing":
            _write_tree(target, others if state in ("ours", "theirs") else {})
        if state == "ours":
            folders._write_marker(target, [])
        before = _listing(tmp)
        try:
            with folders.OutputFolder(target, force=force) as folder:
                if outcome == "commit":
                    stage = folder.stage()
                    (stage / "results.json").write_text("{}")
                    (stage / "omega.png").write_bytes(b"png")
                    folder.commit(stage, "results.json")
                elif outcome is not None:
                    folder.stage()
                    raise outcome("body failed")
        except folders.OutputFolderError:
            assert state == "theirs" and not force or outcome == "commit" and {"results.json", "omega.png"} & set(others)
            assert _listing(tmp) == before
            return
        except (Boom, BaseBoom, OSError) as err:
            assert type(err) is outcome
        after = _listing(tmp)
        for name, data in before.items():  # nothing of before is changed or removed (but fem-couette's marker)
            assert Path(name).name == folders.MARKER or name in after and after[name] == data, name
        new = set(after) - set(before)
        if outcome == "commit":
            rel = str(target.relative_to(tmp))
            assert {f"{rel}/results.json", f"{rel}/omega.png"} <= new
            assert new <= {f"{rel}/results.json", f"{rel}/omega.png", f"{rel}/{folders.MARKER}",
                           *(f"{Path(*target.relative_to(tmp).parts[:i])}/" for i in range(1, depth + 2))}
        else:
            assert after == before, "a run that committed nothing changed something"


# ------------------------------------------------------------------------------------------- regressions
# Each pins one bug the properties above found (now fixed).

def _show_text(text: str, *sets: str) -> tuple[int, str, str]:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scene.toml"
        path.write_text(text)
        return _main(["show", str(path), *_set_args(list(sets))])


def _refused(code, out, err):
    assert code == 2
    _check_one_line_error(err)


@pytest.mark.parametrize("case", ["from_dict", "show-toml", "show-set", "derived-cells"])
def test_bug1_int_too_large_for_a_float(case):
    if case == "from_dict":
        with pytest.raises(SceneError):
            scene.from_dict({"geometry": {"disc_radius": 10**400}})
    elif case == "show-toml":
        _refused(*_show_text("[geometry]\nfill_height = 1" + "0" * 400 + "\n"))
    elif case == "show-set":
        _refused(*_show_text("", "geometry.fill_height=1" + "0" * 400))
    else:  # accepted by validate; derived_numbers divides a float by it
        _refused(*_show_text("", "mesh.kind=uniform", "mesh.cells=[1" + "0" * 400 + ", 1]"))


@pytest.mark.parametrize("case", ["show-toml", "show-set", "from_dict-message"])
def test_bug2_int_with_too_many_digits(case):
    if case == "show-toml":  # tomllib raises a plain ValueError, which read_toml does not catch
        _refused(*_show_text("[solver]\ndegree = 1" + "0" * 5000 + "\n"))
    elif case == "show-set":  # parse_assignment catches only TOMLDecodeError
        _refused(*_show_text("", "solver.degree=1" + "0" * 5000))
    else:  # validate's message repr()s the value
        with pytest.raises(SceneError):
            scene.from_dict({"solver": {"degree": 10**5000}})


@pytest.mark.parametrize("case", ["section", "key", "set"])
def test_bug3_line_break_in_a_key(case):
    if case == "section":
        _refused(*_show_text('"geo\\nmetry" = 1\n'))
    elif case == "key":
        _refused(*_show_text('[geometry]\n"fill\\u2028height" = 1\n'))
    else:
        _refused(*_show_text("", "geometry.fill\rheight=1"))


@pytest.mark.parametrize("case", ["toml", "set"])
def test_bug5_date_in_petsc_options(case):
    if case == "toml":
        _refused(*_show_text("[solver]\npetsc_options = {snes_monitor = 1979-05-27}\n"))
    else:
        _refused(*_show_text("", "solver.petsc_options.snes_monitor=1979-05-27"))


@pytest.mark.parametrize("sets", [
    ["drive.disc_angular_velocity=1e200"],  # Omega_0**2: OverflowError
    ["drive.gravity=5e-324"],  # phi rho g H / 2 / rho underflows to 0: ZeroDivisionError
    ["drive.gravity=1e-300", "material.grain_diameter=1e300"],  # sqrt(g / d) = 0: ZeroDivisionError
], ids=["omega-squared", "p_mid-zero", "g-over-d-zero"])
def test_bug4_derived_numbers_of_an_accepted_scene(sets):
    code, out, err = _show_text("", *sets)
    assert code in (0, 2)
