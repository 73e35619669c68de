"""Reads every VTP file of a sharpct run with VTK's own reader and checks its cells and named
point arrays against summary.json and the PLY files beside them.

usage: vtp_check.py SHARPCT WORKDIR
Runs `sharpct synth cube` and `sharpct run --write vertices,mesh --mesh-format vtp --vtp` in
WORKDIR. Exits 0 (with a visible message) when VTK's Python module is missing: ctest's
SKIP_RETURN_CODE 77 marks it skipped.
"""
import json
import os
import struct
import subprocess
import sys

try:
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy
except ImportError as e:  # pragma: no cover - depends on the machine
    print(f"SKIPPED: VTK's Python module cannot be imported ({e}); install python3-vtk9")
    sys.exit(77)


def read_ply_vertices(path):
    """(count, [(x, y, z, type)]) of a sharpct PLY's vertex element (float x, y, z, uchar type first)."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode().splitlines()
    count = next(int(l.split()[2]) for l in header if l.startswith("element vertex"))
    props = []
    for l in header[header.index(next(l for l in header if l.startswith("element vertex"))) + 1:]:
        if not l.startswith("property"):
            break
        props.append(l.split())
    sizes = {"float": 4, "uchar": 1, "int": 4, "uint": 4, "double": 8, "ushort": 2, "short": 2, "char": 1}
    stride = sum(sizes[p[1]] for p in props)
    names = [p[-1] for p in props]
    out = []
    for i in range(count):
        rec = data[end + i * stride:end + (i + 1) * stride]
        x, y, z = struct.unpack_from("<3f", rec, 0)
        offset = sum(sizes[p[1]] for p in props[:names.index("type")])
        out.append((x, y, z, rec[offset]))
    return count, out


def read_vtp(path):
    r = vtk.vtkXMLPolyDataReader()
    r.SetFileName(path)
    r.Update()
    if r.GetErrorCode() != 0:
        raise AssertionError(f"{path}: VTK reader error {r.GetErrorCode()}")
    return r.GetOutput()


def check(cond, what):
    if not cond:
        raise AssertionError(what)


def check_arrays(pd, path, expected):
    data = pd.GetPointData()
    for name, components in expected.items():
        a = data.GetArray(name)
        check(a is not None, f"{path}: no point array '{name}'")
        check(a.GetNumberOfComponents() == components, f"{path}: '{name}' has {a.GetNumberOfComponents()} components")
        check(a.GetNumberOfTuples() == pd.GetNumberOfPoints(), f"{path}: '{name}' has {a.GetNumberOfTuples()} tuples")


def check_points_file(out, stem):
    vtp, ply = os.path.join(out, stem + ".vtp"), os.path.join(out, stem + ".ply")
    pd = read_vtp(vtp)
    count, verts = read_ply_vertices(ply)
    check(count > 0, f"{ply}: no vertices")
    check(pd.GetNumberOfPoints() == count, f"{vtp}: {pd.GetNumberOfPoints()} points, {ply} {count}")
    check(pd.GetNumberOfVerts() == count, f"{vtp}: {pd.GetNumberOfVerts()} vertex cells for {count} points")
    check(pd.GetNumberOfPolys() == 0, f"{vtp}: polygons in a point set")
    check_arrays(pd, vtp, {"type": 1, "direction": 3, "cube": 3, "gradient_count": 1})
    types = vtk_to_numpy(pd.GetPointData().GetArray("type"))
    pts = vtk_to_numpy(pd.GetPoints().GetData())
    for i, (x, y, z, t) in enumerate(verts):
        check(types[i] == t, f"{vtp}: point {i} type {types[i]}, PLY {t}")
        check(tuple(pts[i]) == (x, y, z), f"{vtp}: point {i} at {tuple(pts[i])}, PLY {(x, y, z)}")
    # every vertex cell holds its own point
    cells = vtk_to_numpy(pd.GetVerts().GetConnectivityArray())
    check(list(cells) == list(range(count)), f"{vtp}: vertex cells are not 0 .. n-1")
    direction = vtk_to_numpy(pd.GetPointData().GetArray("direction"))
    for i, t in enumerate(types):
        length = float((direction[i] ** 2).sum()) ** 0.5
        check((abs(length - 1) < 1e-5) if t == 2 else length == 0, f"{vtp}: point {i} (type {t}) direction length {length}")
    print(f"{stem}.vtp: {count} points, {pd.GetNumberOfVerts()} vertex cells, arrays type/direction/cube/gradient_count")
    return count


def check_mesh(out, summary):
    vtp = os.path.join(out, "mesh.vtp")
    pd = read_vtp(vtp)
    v, t = summary["mesh"]["vertices"], summary["mesh"]["triangles"]
    check(pd.GetNumberOfPoints() == v, f"{vtp}: {pd.GetNumberOfPoints()} points, summary {v}")
    check(pd.GetNumberOfPolys() == t, f"{vtp}: {pd.GetNumberOfPolys()} polygons, summary {t}")
    check(pd.GetNumberOfVerts() == 0, f"{vtp}: vertex cells in the mesh")
    check_arrays(pd, vtp, {"type": 1, "cube": 3})
    offsets = vtk_to_numpy(pd.GetPolys().GetOffsetsArray())
    check(all(offsets[i + 1] - offsets[i] == 3 for i in range(len(offsets) - 1)), f"{vtp}: a cell is not a triangle")
    # Closed: no edge in one triangle (an ambiguous grid face puts four on one edge).
    conn = vtk_to_numpy(pd.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    edges = {}
    for a, b, c in conn:
        for e in ((a, b), (b, c), (c, a)):
            k = (min(e), max(e))
            edges[k] = edges.get(k, 0) + 1
    check(all(n % 2 == 0 for n in edges.values()), f"{vtp}: an edge in an odd number of triangles")
    print(f"mesh.vtp: {v} points, {t} triangles, closed, arrays type/cube")


def main():
    sharpct, work = sys.argv[1], sys.argv[2]
    os.makedirs(work, exist_ok=True)
    volume, out = os.path.join(work, "cube.nrrd"), os.path.join(work, "out")
    subprocess.run([sharpct, "synth", "cube", "-o", volume, "--dims", "40,40,40", "--no-exact"], check=True)
    subprocess.run([sharpct, "run", volume, "-o", out, "--write", "vertices,mesh", "--mesh-format", "vtp",
                    "--vtp", "-q"], check=True)
    with open(os.path.join(out, "summary.json")) as f:
        summary = json.load(f)
    for name in ("features.vtp", "vertices.vtp", "mesh.vtp"):
        check(name in summary["outputs"], f"summary.json outputs lack {name}")
    check_points_file(out, "features")
    check_points_file(out, "vertices")
    check_mesh(out, summary)


if __name__ == "__main__":
    main()
