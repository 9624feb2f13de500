import datetime
import json
import math
import re
import signal

import pytest

import fem_couette

# A coarse but complete paper-like scene: every test that runs the whole pipeline starts from it.
COARSE = {
    "mesh.size": 16.0, "mesh.disc_edge_size": 2.0, "mesh.band_size": 8.0, "mesh.surface_size": 8.0,
    "solver.degree": 1,
}


def coarse_scene(**changes):
    """The default scene (R_s = 180 d, R_o = 1.5 R_s, glass beads) on a coarse P1 mesh, with dotted-key changes."""
    return fem_couette.load_scene(None, {**COARSE, **changes})


@pytest.fixture
def ctrl_c():
    """SIGINT raises KeyboardInterrupt while the test runs, as in a terminal, for tests that raise it in their own
    process (signal.raise_signal): a job started in the background (``./run test &``, nohup) inherits SIGINT
    ignored, and such a test then saw no signal at all (tests/test_reliability.py's moved-in case exited 0)."""
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, inherited)


# TOML writing for the tests that build scene files (tomllib only reads)
def toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else toml_string(key)


def toml_string(s: str) -> str:
    # JSON's escapes are TOML's; DEL is a control character to TOML but not to JSON
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else "inf" if v == math.inf else "-inf" if v == -math.inf else repr(v)
    if isinstance(v, str):
        return toml_string(v)
    if isinstance(v, datetime.date | datetime.time):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml_document(data: dict) -> str:
    lines = [f"{toml_key(k)} = {toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for section, values in data.items():
        if isinstance(values, dict):
            lines += ["", f"[{toml_key(section)}]"] + [f"{toml_key(k)} = {toml_value(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"
