"""Studies: many solves of one scene family, each recorded as a row whether it converged or not."""

from __future__ import annotations

import math
import resource
import time
import traceback
from pathlib import Path

from fem_couette.model.scene import Scene, SceneError
from fem_couette.solvers.newton import ConvergenceError
from fem_couette.solvers.steady import solve


def run_case(scene: Scene, label: str = "", changes: dict | None = None) -> dict:
    """Solve one scene; a failure becomes a row with its diagnosis (reason, stage, message), never a crash."""

    row = {"case": label or scene.name, "changes": changes or {}, "converged": False}
    t0 = time.perf_counter()
    try:
        sol = solve(scene)
    except ConvergenceError as err:
        row.update(wall_s=time.perf_counter() - t0, diagnosis=str(err))
        return row
    except (SceneError, MemoryError) as err:  # pragma: no cover - a bad case definition or too big a mesh
        row.update(wall_s=time.perf_counter() - t0, diagnosis=f"{type(err).__name__}: {err}")
        return row
    except Exception as err:  # noqa: BLE001 - the suite must report every failure, whatever it is
        row.update(wall_s=time.perf_counter() - t0,
                   diagnosis=f"{type(err).__name__}: {err} | {traceback.format_exc(limit=3)}")
        return row
    stages = sol.continuation.stages
    quantities = sol.quantities
    row.update(
        converged=sol.converged, wall_s=time.perf_counter() - t0, dofs=sol.dofs,
        newton_iterations=sol.continuation.iterations, stages=len(stages),
        failed_stages=sum(not s.converged for s in stages),
        final_residual=stages[-1].residuals[-1] if stages[-1].residuals else math.nan,
        final_reason=stages[-1].reason,
        **{name: getattr(quantities, name) for name in ("precession", "regime", "surface_centre", "surface_width",
                                                         "axis_centre", "axis_width", "torque")},
        max_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    )
    return row


def markdown_table(rows: list[dict], keys: list[str]) -> str:
    """The rows as a markdown table of the columns ``keys`` (4 significant digits)."""
    def cell(value):
        if isinstance(value, float):
            return f"{value:.4g}"
        if value is None:
            return "-"
        return str(value).replace("|", "/")

    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(cell(r.get(k)) for k in keys) + " |" for r in rows]
    return "\n".join(lines)


def write_table(rows: list[dict], keys: list[str], path: Path, title: str) -> None:
    """The markdown table under a title, at ``path`` (a benchmark's own committed file)."""
    path.write_text(f"# {title}\n\n{markdown_table(rows, keys)}\n")
