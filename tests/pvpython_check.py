"""Open a DOLFINx XDMF file in ParaView and print what ParaView sees, as one line of JSON.

Run by ParaView's own Python, not the project's:  pvpython tests/pvpython_check.py /ABS/PATH/solution.xdmf [READER]

READER is Xdmf3ReaderT (default; the reader DOLFINx's developers recommend) or Xdmf3ReaderS. Both read
DOLFINx's layout (a "mesh" grid, a "boundaries" meshtags grid and one temporal collection per function)
as a multiblock dataset of one unstructured-grid block per grid. The legacy "XDMFReader" (Xdmf2) dies with
SIGSEGV (in xdmf2::XdmfDOM::FindElement) on DOLFINx's files and is not offered.

The JSON record:
    reader, paraview_version, file, timesteps,
    point_arrays, cell_arrays         names (sorted) over all blocks,
    points, cells                     of the blocks that carry point arrays (all share the mesh),
    total_points, total_cells         summed over all blocks (the mesh is repeated once per grid),
    blocks                            [{points, cells, point_arrays, cell_arrays}] per leaf block,
    ranges                            {name: [min, max]} of every point and cell array (component 0; NaN
                                      left out, as in ParaView; inf kept),
    types                             {name: VTK array class}, e.g. vtkTypeFloat64Array,
    nonfinite                         {name: how many values are NaN or +-inf}.
Non-finite numbers are written as the strings "inf", "-inf", "nan" so that the line is strict JSON.
Exits 1 (after printing a record with "error") if the file does not exist or yields no points or arrays.
"""

import json
import math
import os
import sys

READERS = ("Xdmf3ReaderT", "Xdmf3ReaderS")


def number(x):
    x = float(x)
    return x if math.isfinite(x) else ("nan" if math.isnan(x) else ("inf" if x > 0 else "-inf"))


def fail(record, message):
    record["error"] = message
    print(json.dumps(record, allow_nan=False))
    sys.stdout.flush()
    sys.exit(1)


def main(argv):
    if len(argv) not in (2, 3) or (len(argv) == 3 and argv[2] not in READERS):
        sys.stderr.write("usage: pvpython pvpython_check.py /ABS/PATH/file.xdmf [%s]\n" % "|".join(READERS))
        return 2
    path = os.path.abspath(argv[1])
    reader_name = argv[2] if len(argv) == 3 else READERS[0]
    record = {"reader": reader_name, "file": path}
    if not os.path.isfile(path):
        fail(record, "no such file")

    import numpy as np
    from paraview import servermanager, simple
    from vtkmodules.util.numpy_support import vtk_to_numpy

    record["paraview_version"] = "%d.%d.%d" % (
        servermanager.vtkSMProxyManager.GetVersionMajor(),
        servermanager.vtkSMProxyManager.GetVersionMinor(),
        servermanager.vtkSMProxyManager.GetVersionPatch(),
    )
    reader = getattr(simple, reader_name)(FileName=[path])
    reader.UpdatePipeline()
    steps = reader.TimestepValues  # a VectorProperty for a series, a single number, or None
    if steps is None:
        steps = []
    elif isinstance(steps, (int, float)):
        steps = [steps]
    record["timesteps"] = [number(t) for t in list(steps)]
    if len(record["timesteps"]) > 1:  # a time series: read its last frame
        reader.UpdatePipeline(time=float(record["timesteps"][-1]))
        simple.GetAnimationScene().AnimationTime = float(record["timesteps"][-1])

    data = servermanager.Fetch(reader)
    if data is None:
        fail(record, "the reader produced no data")
    leaves = [data]
    if data.IsA("vtkCompositeDataSet"):
        leaves = []
        it = data.NewIterator()
        it.SkipEmptyNodesOn()
        it.InitTraversal()
        while not it.IsDoneWithTraversal():
            leaves.append(it.GetCurrentDataObject())
            it.GoToNextItem()

    blocks, ranges, types, nonfinite = [], {}, {}, {}
    for leaf in leaves:
        if not leaf.IsA("vtkDataSet"):
            continue
        block = {"points": leaf.GetNumberOfPoints(), "cells": leaf.GetNumberOfCells(),
                 "point_arrays": [], "cell_arrays": []}
        for kind, fields in (("point_arrays", leaf.GetPointData()), ("cell_arrays", leaf.GetCellData())):
            for k in range(fields.GetNumberOfArrays()):
                array = fields.GetArray(k)
                if array is None:  # not a numeric array
                    continue
                name = array.GetName()
                block[kind].append(name)
                values = vtk_to_numpy(array).astype(np.float64).reshape(array.GetNumberOfTuples(), -1)[:, 0]
                number_values = values[~np.isnan(values)]  # NaN is left out, as ParaView's own ranges do
                lo, hi = ((float(number_values.min()), float(number_values.max())) if number_values.size
                          else (math.nan, math.nan))
                if name in ranges:  # the same name in several blocks: the overall range
                    lo, hi = min(lo, ranges[name][0]), max(hi, ranges[name][1])
                ranges[name] = [lo, hi]
                types[name] = array.GetClassName()
                nonfinite[name] = int((~np.isfinite(values)).sum()) + nonfinite.get(name, 0)
        blocks.append(block)

    carriers = [b for b in blocks if b["point_arrays"]]
    record.update({
        "point_arrays": sorted({n for b in blocks for n in b["point_arrays"]}),
        "cell_arrays": sorted({n for b in blocks for n in b["cell_arrays"]}),
        "points": max((b["points"] for b in carriers), default=0),
        "cells": max((b["cells"] for b in carriers), default=0),
        "total_points": sum(b["points"] for b in blocks),
        "total_cells": sum(b["cells"] for b in blocks),
        "blocks": blocks,
        "ranges": {n: [number(lo), number(hi)] for n, (lo, hi) in ranges.items()},
        "types": types,
        "nonfinite": nonfinite,
    })
    if len({(b["points"], b["cells"]) for b in carriers}) > 1:
        fail(record, "the blocks carrying point arrays differ in size")
    if record["total_points"] == 0 or not record["point_arrays"]:
        fail(record, "the reader produced no points or no point arrays")
    print(json.dumps(record, allow_nan=False))
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
