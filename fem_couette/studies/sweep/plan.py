"""The cases of a sweep: values of the --vary keys (ranges, lists, units), their Cartesian product, each
case's neighbour in the warm-start chain, the chunks of --processes, and each case's key."""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass

import numpy as np

from fem_couette.model.scene import Scene, SceneError, _fmt, replace

UNITS = {"R_s": ("geometry", "disc_radius"), "d": ("material", "grain_diameter")}


MAX_VALUES = 100_000  # values of one --vary


DIGITS = 12  # significant digits of generated values: 0.39 + 3 * 0.01 is 0.42, the same up and down


def _round(value: float, scale: float) -> float:
    """``value`` to DIGITS significant digits of ``scale``: range values become the decimals they stand for."""
    if value == 0 or not math.isfinite(value):
        return value
    digits = DIGITS - 1 - math.floor(math.log10(abs(scale or value)))
    return float(round(value, digits)) + 0.0  # + 0.0: no -0.0


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SceneError(f"{what}: {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise SceneError(f"{what}: {text.strip()!r} is not finite")
    return value


def parse_values(text: str, what: str = "values") -> list[float]:
    """``"a:b:step"`` -> [a, a + step, ..., b] (b included within round-off; step < 0 runs downwards),
    ``"a,b,c"`` -> as listed, ``"a"`` -> [a]. ``what`` names the option in the error messages."""
    body = text.strip()
    if not body:
        raise SceneError(f"{what}: no values (expected a:b:step or a,b,c)")
    if ":" in body:
        parts = body.split(":")
        if len(parts) != 3:
            raise SceneError(f"{what}: {body!r}: expected start:stop:step, e.g. 0.39:0.84:0.01")
        a, b, step = (_number(p, what) for p in parts)
        if step == 0:
            raise SceneError(f"{what}: {body!r}: the step must not be 0")
        span = (b - a) / step
        if span < -1e-9:
            raise SceneError(f"{what}: {body!r}: a step of {_fmt(step)} never reaches {_fmt(b)} from {_fmt(a)} "
                             f"(use {_fmt(-step)} to sweep the other way)")
        count = math.floor(span + 1e-9) + 1
        if count > MAX_VALUES:
            raise SceneError(f"{what}: {body!r}: {count} values, more than {MAX_VALUES}")
        scale = max(abs(a), abs(b), abs(step))
        return [_round(a + i * step, scale) for i in range(count)]
    items = body.split(",")
    if any(not item.strip() for item in items):
        raise SceneError(f"{what}: {body!r}: an empty item in the list")
    return [_number(item, what) for item in items]


def _default_value(scene: Scene, key: str, what: str):
    data = scene.to_dict()
    section, _, name = key.partition(".")
    if section not in data or not isinstance(data[section], dict):
        sections = ", ".join(k for k, v in data.items() if isinstance(v, dict))
        raise SceneError(f"{what}: unknown key {key!r} (sections: {sections})")
    if name not in data[section]:
        raise SceneError(f"{what}: unknown key {key!r} (known in {section}: {', '.join(sorted(data[section]))})")
    value = data[section][name]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SceneError(f"{what}: {key} = {_fmt(value)} is not a number and cannot be swept")
    return value


def parse_vary(text: str, scene: Scene) -> tuple[str, list[float]]:
    """``"geometry.fill_height=0.39:0.84:0.01*R_s"`` -> ("geometry.fill_height", [0.0351, ..., 0.0756]).

    Units: ``*R_s`` multiplies by geometry.disc_radius of ``scene``, ``*d`` by material.grain_diameter; the
    products are rounded to 12 significant digits. Integer keys (solver.degree, ...) take integral values.
    Raises SceneError naming the key or the value. The values of each case are checked against the whole
    scene by :func:`plan` (and :func:`run`) before anything is solved."""
    what = f"--vary {text.strip()}"
    if "=" not in text:
        raise SceneError(f"{what}: expected KEY=VALUES, e.g. geometry.fill_height=0.39:0.84:0.01*R_s")
    key, spec = (t.strip() for t in text.split("=", 1))
    default = _default_value(scene, key, what)
    factor = 1.0
    if "*" in spec:
        spec, unit = (t.strip() for t in spec.rsplit("*", 1))
        if unit not in UNITS:
            raise SceneError(f"{what}: unknown unit {unit!r} (known: {', '.join('*' + u for u in UNITS)})")
        section, name = UNITS[unit]
        factor = getattr(getattr(scene, section), name)
    values = parse_values(spec, what)
    if factor != 1.0:
        values = [_round(v * factor, v * factor) for v in values]
    if isinstance(default, int):
        if any(v != int(v) for v in values):
            raise SceneError(f"{what}: {key} takes integers, got {', '.join(_fmt(v) for v in values if v != int(v))}")
        return key, [int(v) for v in values]
    return key, values


@dataclass
class Case:
    """One case of a sweep: its position, its swept values, its resolved scene, and the index of the case
    whose field starts it (None: from rest)."""

    index: int
    values: dict
    scene: Scene
    previous: int | None


def _neighbour(position: tuple[int, ...], shape: tuple[int, ...]) -> int | None:
    """Flat index of the chain neighbour of a grid position: one step back along the last axis whose index
    is non-zero with all later axes at 0 (the previous value of the last key; a row's first case continues
    from the previous row's first case)."""
    for axis in reversed(range(len(shape))):
        if position[axis] > 0:
            previous = list(position)
            previous[axis] -= 1
            return int(np.ravel_multi_index(previous, shape))
    return None


def chunks(total: int, processes: int) -> list[range]:
    """The case indices split into ``processes`` contiguous, nearly equal chunks (the first ones longer)."""
    processes = max(1, min(processes, total))
    size, extra = divmod(total, processes)
    bounds = [0]
    for n in range(processes):
        bounds.append(bounds[-1] + size + (n < extra))
    return [range(a, b) for a, b in zip(bounds[:-1], bounds[1:])]


def plan(scene: Scene, vary: list[tuple[str, list]], warm: bool = True, processes: int = 1) -> list[Case]:
    """The cases of a sweep in sweep order (the last key fastest), each scene validated (SceneError naming
    the case, the key and the value), with their warm-start neighbours within each process's chunk."""
    if not vary:
        raise SceneError("--vary: nothing to sweep (give at least one --vary KEY=VALUES)")
    keys = [key for key, _ in vary]
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    if repeated:
        raise SceneError(f"--vary {repeated[0]}: given more than once")
    for key, values in vary:
        if not values:
            raise SceneError(f"--vary {key}: no values")
    shape = tuple(len(values) for _, values in vary)
    total = math.prod(shape)
    if total > MAX_VALUES:
        raise SceneError(f"--vary: {' x '.join(map(str, shape))} = {total} cases, more than {MAX_VALUES}")
    start_of = {}
    for r in chunks(total, processes):
        for i in r:
            start_of[i] = r.start
    cases = []
    for index, position in enumerate(itertools.product(*(range(n) for n in shape))):
        values = {key: vary[axis][1][i] for axis, (key, i) in enumerate(zip(keys, position))}
        try:
            case_scene = replace(scene, **values)
        except SceneError as err:
            shown = ", ".join(f"{k} = {_fmt(v)}" for k, v in values.items())
            raise SceneError(f"--vary: case {index} ({shown}): {err}") from None
        previous = _neighbour(position, shape) if warm else None
        if previous is not None and previous < start_of[index]:
            previous = None  # the neighbour belongs to another process's chain
        cases.append(Case(index, values, case_scene, previous))
    return cases


def case_key(scene: Scene, start: str | None) -> str:
    """16 hex digits of SHA-256 of the resolved scene and of the start ("cold", or "warm from KEY")."""
    text = json.dumps({"scene": scene.to_dict(), "start": "cold" if start is None else f"warm from {start}"},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
