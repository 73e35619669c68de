#!/usr/bin/python3
"""Independent checker of sharpct output files (PLY point sets and gradients.h5).

It shares no code with sharpct: PLY files are read twice, by VTK's vtkPLYReader and by
parsing the header text and the binary body here with numpy; gradients.h5 is read with h5py
and, as the VTKHDF ImageData file it also is, with VTK's vtkHDFReader, and the two compared.
Run it with the system python (/usr/bin/python3), which has python3-vtk9, python3-h5py and
python3-numpy.

Modes (can be combined):
  --ply FILE / --h5 FILE      check the structure of one file
  --expect-json FILE          compare those files to expected contents (written by
                              tests/io/independent_reader_test.cpp), schema:
        {"tolerance": 1e-6,
         "ply": {"comments": [str], "vertices": [{"position": [x,y,z], "type": t,
                 "direction": [dx,dy,dz], "cube": [i,j,k], "gradients": n}]},
         "h5": {"dims": [nx,ny,nz], "spacing": [3], "origin": [3], "directions": [9],
                "gradient": [flat, x fastest, component fastest], "reliable": [flat]}}
  --dir DIR                   check a run's output folder: features.ply, vertices.ply and
                              gradients.h5 where present (at least one must be), no stray
                              temporaries (.NAME.tmp-*), cube indices inside the grid

Float tolerance: a value passes if |found - expected| <= tol * max(1, |expected|), tol from
the expectation file (default 1e-6). float32 keeps ~6e-8 relative precision, so a correct
writer is far inside that, while a wrong field, swapped axis or byte order is far outside.

Prints one JSON object (counts per file and every problem found) and exits 0 when there is
no problem, 1 when a check failed, 2 on bad usage.
"""

import argparse
import glob
import json
import math
import os
import sys

import numpy as np

# The vertex record sharpct writes, in file order (see include/sharpct/io/ply.hpp).
PLY_VERTEX_PROPERTIES = [
    ("float", "x"), ("float", "y"), ("float", "z"), ("uchar", "type"),
    ("float", "dx"), ("float", "dy"), ("float", "dz"),
    ("int", "cube_i"), ("int", "cube_j"), ("int", "cube_k"), ("uchar", "gradients"),
]
PLY_NUMPY = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "<i2", "int16": "<i2", "ushort": "<u2", "uint16": "<u2",
    "int": "<i4", "int32": "<i4", "uint": "<u4", "uint32": "<u4",
    "float": "<f4", "float32": "<f4", "double": "<f8", "float64": "<f8",
}
OUTPUT_NAMES = ["features.ply", "vertices.ply", "gradients.h5"]
SLAB_VERTICES = 1 << 22  # rows per pass over large files, bounds memory
# The VTKHDF view of gradients.h5: point arrays and their components.
VTKHDF_POINT_ARRAYS = {"gradient": 3, "reliable": 1}
# vtkHDFReader reads what it is asked for into memory; above this many vertices the VTK pass
# reads three planes (first, middle, last) instead of the whole grid.
VTK_WHOLE_READ_VERTICES = 1 << 24


class Checker:
    def __init__(self):
        self.problems = []

    def fail(self, where, what):
        self.problems.append(f"{where}: {what}")

    def close(self, where, name, found, expected, tol):
        found = np.asarray(found, dtype=np.float64).ravel()
        expected = np.asarray(expected, dtype=np.float64).ravel()
        if found.shape != expected.shape:
            self.fail(where, f"{name}: {found.size} values, expected {expected.size}")
            return
        bad = np.abs(found - expected) > tol * np.maximum(1.0, np.abs(expected))
        bad |= np.isnan(found) != np.isnan(expected)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            self.fail(where, f"{name}: {int(bad.sum())} values differ, first at {i}: "
                             f"found {found[i]!r}, expected {expected[i]!r} (tol {tol})")


# ------------------------------------------------------------------------------------------
# PLY

def parse_ply_header(path):
    """Header of a PLY file: dict(format, comments, elements, header_bytes)."""
    with open(path, "rb") as f:
        head = f.read(1 << 16)
    end = head.find(b"end_header\n")
    if not head.startswith(b"ply\n") or end < 0:
        raise ValueError("not a PLY file with a '\\n' header ending in 'end_header'")
    header_bytes = end + len(b"end_header\n")
    info = {"format": None, "comments": [], "elements": [], "header_bytes": header_bytes}
    for line in head[:end].decode("ascii").split("\n")[1:]:
        words = line.split()
        if not words:
            continue
        if words[0] == "format":
            info["format"] = " ".join(words[1:])
        elif words[0] == "comment":
            info["comments"].append(line[len("comment "):])
        elif words[0] == "element":
            # int() reads leading zeros as decimal, which is what the PLY count field means.
            info["elements"].append({"name": words[1], "count": int(words[2]),
                                     "count_text": words[2], "properties": []})
        elif words[0] == "property":
            if words[1] == "list":
                raise ValueError(f"list property in '{line}' (sharpct writes none)")
            info["elements"][-1]["properties"].append((words[1], words[2]))
        else:
            raise ValueError(f"unknown header line '{line}'")
    return info


def read_ply_numpy(path, chk):
    """Parses the header and maps the body; returns (header, structured array) or None."""
    where = os.path.basename(path)
    try:
        info = parse_ply_header(path)
    except (OSError, ValueError, UnicodeDecodeError) as e:
        chk.fail(where, f"cannot parse header: {e}")
        return None
    if info["format"] != "binary_little_endian 1.0":
        chk.fail(where, f"format '{info['format']}', expected 'binary_little_endian 1.0'")
        return None
    if [e["name"] for e in info["elements"]] != ["vertex"]:
        chk.fail(where, f"elements {[e['name'] for e in info['elements']]}, expected ['vertex']")
        return None
    element = info["elements"][0]
    if element["properties"] != PLY_VERTEX_PROPERTIES:
        chk.fail(where, f"vertex properties {element['properties']}, "
                        f"expected {PLY_VERTEX_PROPERTIES}")
        return None
    if len(element["count_text"]) < 10:
        chk.fail(where, f"vertex count field '{element['count_text']}' is not the fixed "
                        "10-digit field sharpct writes")
    dtype = np.dtype([(name, PLY_NUMPY[t]) for t, name in element["properties"]])
    assert dtype.itemsize == 38, dtype.itemsize  # packed: numpy adds no padding here
    n = element["count"]
    size = os.path.getsize(path)
    expected_size = info["header_bytes"] + n * dtype.itemsize
    if size != expected_size:
        chk.fail(where, f"{size} bytes, expected {expected_size} for {n} vertices "
                        "(count not patched, or file truncated?)")
        return None
    if n == 0:
        return info, np.zeros(0, dtype=dtype)
    return info, np.memmap(path, dtype=dtype, mode="r", offset=info["header_bytes"], shape=(n,))


def read_ply_vtk(path, chk):
    """Positions and comments as vtkPLYReader sees them, or None."""
    import vtk  # only here: --no-vtk runs need no VTK
    from vtk.util.numpy_support import vtk_to_numpy

    where = os.path.basename(path) + " (vtkPLYReader)"
    reader = vtk.vtkPLYReader()
    reader.SetFileName(path)
    # VTK reports read errors through its output window, not exceptions; count them.
    errors = []
    reader.AddObserver("ErrorEvent", lambda obj, ev: errors.append(ev))
    reader.Update()
    if errors or reader.GetErrorCode() != 0:
        chk.fail(where, f"read failed (error code {reader.GetErrorCode()})")
        return None
    out = reader.GetOutput()
    points = out.GetPoints()
    positions = (vtk_to_numpy(points.GetData()).astype(np.float64) if points is not None
                 else np.zeros((0, 3)))
    comments_array = reader.GetComments()
    comments = [comments_array.GetValue(i) for i in range(comments_array.GetNumberOfValues())]
    arrays = {}
    point_data = out.GetPointData()
    for i in range(point_data.GetNumberOfArrays()):
        arrays[point_data.GetArrayName(i)] = vtk_to_numpy(point_data.GetArray(i))
    return {"positions": positions, "comments": comments, "arrays": arrays}


def check_ply(path, chk, use_vtk=True, grid_dims=None, expect=None, tol=1e-6):
    where = os.path.basename(path)
    parsed = read_ply_numpy(path, chk)
    if parsed is None:
        return {"path": path, "parsed": False}
    info, v = parsed
    n = len(v)
    summary = {"path": path, "vertices": n, "smooth": 0, "edge": 0, "corner": 0,
               "comments": info["comments"]}
    # One pass in slabs: a real run's file can hold tens of millions of vertices.
    bad_type = nonfinite = bad_direction = bad_cube = 0
    for start in range(0, n, SLAB_VERTICES):
        s = v[start:start + SLAB_VERTICES]
        t = np.asarray(s["type"])
        summary["smooth"] += int((t == 1).sum())
        summary["edge"] += int((t == 2).sum())
        summary["corner"] += int((t == 3).sum())
        bad_type += int((~np.isin(t, [1, 2, 3])).sum())
        xyz = np.stack([s["x"], s["y"], s["z"]], axis=1)
        d = np.stack([s["dx"], s["dy"], s["dz"]], axis=1).astype(np.float64)
        nonfinite += int((~np.isfinite(xyz).all(axis=1) | ~np.isfinite(d).all(axis=1)).sum())
        length = np.sqrt((d * d).sum(axis=1))
        bad_direction += int(((t == 2) & (np.abs(length - 1.0) > 1e-3)).sum())
        bad_direction += int(((t != 2) & (length != 0.0)).sum())
        cube = np.stack([s["cube_i"], s["cube_j"], s["cube_k"]], axis=1)
        bad_cube += int((cube < 0).any(axis=1).sum())
        if grid_dims is not None:
            bad_cube += int((cube >= np.asarray(grid_dims) - 1).any(axis=1).sum())
    if bad_type:
        chk.fail(where, f"{bad_type} vertices with a type other than 1, 2, 3")
    if nonfinite:
        chk.fail(where, f"{nonfinite} vertices with a non-finite position or direction")
    if bad_direction:
        chk.fail(where, f"{bad_direction} vertices whose direction is not unit (edges) or "
                        "zero (smooth, corner)")
    if bad_cube:
        chk.fail(where, f"{bad_cube} vertices with a cube index outside the cube grid"
                        + (f" of dims {list(grid_dims)}" if grid_dims is not None else ""))

    if use_vtk:
        seen = read_ply_vtk(path, chk)
        if seen is not None:
            summary["vtk_point_arrays"] = sorted(seen["arrays"])
            if seen["positions"].shape[0] != n:
                chk.fail(where, f"vtkPLYReader sees {seen['positions'].shape[0]} points, "
                                f"the header says {n}")
            elif n:
                xyz = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
                if not np.array_equal(seen["positions"], xyz):
                    chk.fail(where, "vtkPLYReader positions differ from the parsed body")
            if seen["comments"] != info["comments"]:
                chk.fail(where, f"vtkPLYReader comments {seen['comments']} differ from the "
                                f"header's {info['comments']}")
            # vtkPLYReader (VTK 9.1) exposes only standard properties (normals, colours,
            # texture coordinates), not type/cube/gradients; compare any it does expose.
            for name, values in seen["arrays"].items():
                if name in v.dtype.names and len(values) == n:
                    chk.close(where, f"vtk array '{name}'", values, v[name], 0.0)

    if expect is not None:
        want = expect.get("vertices", [])
        if "comments" in expect and info["comments"] != expect["comments"]:
            chk.fail(where, f"comments {info['comments']}, expected {expect['comments']}")
        if n != len(want):
            chk.fail(where, f"{n} vertices, expected {len(want)}")
        else:
            def field(key):
                return [w[key] for w in want]
            xyz = np.stack([v["x"], v["y"], v["z"]], axis=1)
            chk.close(where, "position", xyz, field("position"), tol)
            chk.close(where, "type", v["type"], field("type"), 0.0)
            d = np.stack([v["dx"], v["dy"], v["dz"]], axis=1)
            chk.close(where, "direction", d, field("direction"), tol)
            cube = np.stack([v["cube_i"], v["cube_j"], v["cube_k"]], axis=1)
            chk.close(where, "cube", cube, field("cube"), 0.0)
            chk.close(where, "gradients", v["gradients"], field("gradients"), 0.0)
    summary["parsed"] = True
    return summary


# ------------------------------------------------------------------------------------------
# gradients.h5

def check_h5(path, chk, expect=None, tol=1e-6, use_vtk=True):
    import h5py

    where = os.path.basename(path)
    summary = {"path": path}
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        chk.fail(where, f"cannot open with h5py: {e}")
        return summary
    with f:
        attrs = {}
        for name, kind in (("dims", "i"), ("spacing", "f"), ("origin", "f")):
            if name not in f.attrs:
                chk.fail(where, f"no root attribute '{name}'")
                continue
            a = np.asarray(f.attrs[name])
            if a.shape != (3,) or a.dtype.kind != kind or a.dtype.itemsize != 8:
                chk.fail(where, f"attribute '{name}' is {a.dtype}{list(a.shape)}, expected "
                                f"{'int64' if kind == 'i' else 'float64'}[3]")
            attrs[name] = a.tolist()
        directions = None
        if "directions" in f.attrs:
            d = np.asarray(f.attrs["directions"])
            if d.shape != (9,) or d.dtype.kind != "f":
                chk.fail(where, f"attribute 'directions' is {d.dtype}{list(d.shape)}, "
                                "expected float64[9]")
            else:
                directions = d.tolist()
                summary["directions"] = directions
        summary.update(attrs)
        if "dims" not in attrs:
            return summary
        nx, ny, nz = (int(x) for x in attrs["dims"])
        specs = {"gradient": ((nz, ny, nx, 3), np.dtype("<f4")),
                 "reliable": ((nz, ny, nx), np.dtype("u1"))}
        for name, (shape, dtype) in specs.items():
            if name not in f:
                chk.fail(where, f"no dataset '/{name}'")
                return summary
            ds = f[name]
            if ds.shape != shape or ds.dtype != dtype:
                chk.fail(where, f"dataset '/{name}' is {ds.dtype}{list(ds.shape)}, expected "
                                f"{dtype}{list(shape)}")
                return summary
            summary[name + "_chunks"] = list(ds.chunks) if ds.chunks else None
            if ds.compression is not None:
                summary[name + "_compression"] = ds.compression
        # Slabs of z bound memory for large grids.
        reliable = nonfinite = bad_flag = 0
        slab = max(1, SLAB_VERTICES // max(1, nx * ny))
        for z0 in range(0, nz, slab):
            g = f["gradient"][z0:z0 + slab]
            r = f["reliable"][z0:z0 + slab]
            reliable += int(np.count_nonzero(r))
            bad_flag += int((r > 1).sum())
            nonfinite += int((~np.isfinite(g)).any(axis=-1).sum())
        summary.update({"vertices": nx * ny * nz, "reliable": reliable,
                        "nonfinite_gradients": nonfinite})
        if bad_flag:
            chk.fail(where, f"{bad_flag} reliable flags other than 0 or 1")
        if "spacing" in attrs and "origin" in attrs:
            geometry = ((nx, ny, nz), attrs["spacing"], attrs["origin"], directions)
            if check_vtkhdf_layout(f, where, chk, *geometry) and use_vtk:
                summary["vtk"] = check_h5_vtk(path, chk, f, *geometry)
        if expect is not None:
            for name in ("dims", "spacing", "origin"):
                if name in expect:
                    chk.close(where, f"attribute '{name}'", attrs.get(name, []), expect[name],
                              0.0 if name == "dims" else tol)
            if "directions" in expect:
                chk.close(where, "attribute 'directions'",
                          directions if directions is not None else [], expect["directions"], tol)
            if "gradient" in expect:
                chk.close(where, "dataset '/gradient'", f["gradient"][...], expect["gradient"],
                          tol)
            if "reliable" in expect:
                chk.close(where, "dataset '/reliable'", f["reliable"][...], expect["reliable"],
                          0.0)
    return summary


def direction_rows(directions):
    """VTK's direction matrix D (3x3) from the `directions` attribute: the world vectors of
    grid x, y, z, which are D's columns."""
    if directions is None:
        return np.eye(3)
    return np.asarray(directions, dtype=np.float64).reshape(3, 3).T


def check_vtkhdf_layout(f, where, chk, dims, spacing, origin, directions):
    """The /VTKHDF group as h5py sees it: attributes and hard links to the root datasets."""
    import h5py

    if "VTKHDF" not in f or not isinstance(f["VTKHDF"], h5py.Group):
        chk.fail(where, "no group '/VTKHDF'")
        return False
    g = f["VTKHDF"]
    nx, ny, nz = dims
    expected = {"Version": [1, 0], "WholeExtent": [0, nx - 1, 0, ny - 1, 0, nz - 1],
                "Origin": origin, "Spacing": spacing,
                "Direction": direction_rows(directions).ravel().tolist()}
    for name, want in expected.items():
        if name not in g.attrs:
            chk.fail(where, f"/VTKHDF has no attribute '{name}'")
            continue
        a = np.asarray(g.attrs[name])
        if a.ndim != 1:
            chk.fail(where, f"/VTKHDF attribute '{name}' has shape {a.shape}, expected 1-D")
        chk.close(where, f"/VTKHDF attribute '{name}'", a, want, 0.0)
    if "Type" not in g.attrs:
        chk.fail(where, "/VTKHDF has no attribute 'Type'")
    else:
        attr = g.attrs.get_id("Type")
        t = attr.get_type()
        # What VTK's readers accept: an ASCII string whose stored size is its length.
        if (not isinstance(t, h5py.h5t.TypeStringID) or t.is_variable_str()
                or t.get_cset() != h5py.h5t.CSET_ASCII or attr.shape != ()
                or attr.get_storage_size() != len(b"ImageData")
                or bytes(g.attrs["Type"]) != b"ImageData"):
            chk.fail(where, f"/VTKHDF attribute 'Type' is {g.attrs['Type']!r} "
                            f"({t.__class__.__name__}, shape {attr.shape}, "
                            f"{attr.get_storage_size()} bytes), expected the scalar fixed-length "
                            "ASCII string 'ImageData' of 9 bytes")
    if "PointData" not in g:
        chk.fail(where, "no group '/VTKHDF/PointData'")
        return False
    pd = g["PointData"]
    if sorted(pd.keys()) != sorted(VTKHDF_POINT_ARRAYS):
        chk.fail(where, f"/VTKHDF/PointData holds {sorted(pd.keys())}, "
                        f"expected {sorted(VTKHDF_POINT_ARRAYS)}")
    for name in VTKHDF_POINT_ARRAYS:
        if name not in pd:
            continue
        if not isinstance(pd.get(name, getlink=True), h5py.HardLink) or pd[name] != f[name]:
            chk.fail(where, f"/VTKHDF/PointData/{name} is not a hard link to /{name}")
    return True


def read_vtkhdf(path, chk, extent=None):
    """The vtkImageData vtkHDFReader makes of path (of extent, or the whole grid), or None."""
    import vtk

    where = os.path.basename(path) + " (vtkHDFReader)"
    reader = vtk.vtkHDFReader()
    reader.SetFileName(path)
    errors = []
    reader.AddObserver("ErrorEvent", lambda obj, ev: errors.append(ev))
    if extent is None:
        reader.Update()
    else:
        reader.UpdateInformation()
        reader.UpdateExtent(extent)
    image = reader.GetOutput()
    if errors or image is None or not image.IsA("vtkImageData"):
        chk.fail(where, "read failed" + (f" ({len(errors)} errors)" if errors else ""))
        return None
    return image


def check_h5_vtk(path, chk, f, dims, spacing, origin, directions):
    """Reads gradients.h5 with vtkHDFReader and compares it to what h5py read."""
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    where = os.path.basename(path) + " (vtkHDFReader)"
    nx, ny, nz = dims
    version = (vtk.vtkVersion.GetVTKMajorVersion(), vtk.vtkVersion.GetVTKMinorVersion())
    if version <= (9, 1) and (ny == 1 or nz == 1):
        # VTK 9.1 drops such an axis from the arrays' shape and then misreads them (it crashes).
        return {"skipped": f"VTK {version[0]}.{version[1]} cannot read a grid one vertex thick "
                           "along y or z"}
    if nx * ny * nz <= VTK_WHOLE_READ_VERTICES:
        planes = [None]
    else:
        planes = sorted({0, nz // 2, nz - 1})
    summary = {"read": "whole grid" if planes == [None] else f"planes {planes}"}
    rows = direction_rows(directions)
    for z in planes:
        extent = None if z is None else (0, nx - 1, 0, ny - 1, z, z)
        image = read_vtkhdf(path, chk, extent)
        if image is None:
            return summary
        if image.GetDimensions() != (nx, ny, nz if z is None else 1):
            chk.fail(where, f"dimensions {image.GetDimensions()}, expected {(nx, ny, nz)}"
                            + ("" if z is None else f" of plane {z}"))
            return summary
        chk.close(where, "spacing", image.GetSpacing(), spacing, 0.0)
        chk.close(where, "origin", image.GetOrigin(), origin, 0.0)
        m = image.GetDirectionMatrix()
        chk.close(where, "direction matrix",
                  [[m.GetElement(r, c) for c in range(3)] for r in range(3)], rows, 0.0)
        point_data = image.GetPointData()
        names = sorted(point_data.GetArrayName(i) for i in range(point_data.GetNumberOfArrays()))
        summary["point_arrays"] = names
        if names != sorted(VTKHDF_POINT_ARRAYS):
            chk.fail(where, f"point arrays {names}, expected {sorted(VTKHDF_POINT_ARRAYS)}")
            return summary
        count = nx * ny * (nz if z is None else 1)
        for name, components in VTKHDF_POINT_ARRAYS.items():
            a = point_data.GetArray(name)
            if a.GetNumberOfTuples() != count or a.GetNumberOfComponents() != components:
                chk.fail(where, f"point array '{name}' has {a.GetNumberOfTuples()} tuples of "
                                f"{a.GetNumberOfComponents()}, expected {count} of {components}")
                continue
            # VTK's point order is x fastest, as the datasets' C order; the same bits.
            stored = f[name][...] if z is None else f[name][z:z + 1]
            chk.close(where, f"point array '{name}'" + ("" if z is None else f" in plane {z}"),
                      vtk_to_numpy(a), stored.reshape(count, components).squeeze(), 0.0)
        # World positions: the reader's own output ignores the direction matrix (VTK fills the
        # matrix without recomputing the image's transform); a copy applies it. Corners of the
        # grid against origin + D (index * spacing).
        placed = vtk.vtkImageData()
        placed.ShallowCopy(image)
        for ijk in ((0, 0, 0), (nx - 1, 0, 0), (0, ny - 1, 0), (0, 0, nz - 1),
                    (nx - 1, ny - 1, nz - 1)):
            found = [0.0, 0.0, 0.0]
            placed.TransformIndexToPhysicalPoint(*ijk, found)
            want = np.asarray(origin) + rows @ (np.asarray(ijk) * np.asarray(spacing))
            chk.close(where, f"world position of vertex {ijk}", found, want, 1e-12)
    return summary


# ------------------------------------------------------------------------------------------

def check_dir(directory, chk, use_vtk):
    summary = {"dir": directory}
    if not os.path.isdir(directory):
        chk.fail(directory, "not a folder")
        return summary
    stray = sorted(glob.glob(os.path.join(glob.escape(directory), ".*.tmp-*")))
    if stray:
        chk.fail(directory, f"stray temporary outputs {[os.path.basename(s) for s in stray]}")
    present = [n for n in OUTPUT_NAMES if os.path.isfile(os.path.join(directory, n))]
    if not present:
        chk.fail(directory, f"none of {OUTPUT_NAMES} present")
    dims = None
    if "gradients.h5" in present:
        summary["gradients.h5"] = check_h5(os.path.join(directory, "gradients.h5"), chk,
                                           use_vtk=use_vtk)
        dims = summary["gradients.h5"].get("dims")
    for name in ("features.ply", "vertices.ply"):
        if name in present:
            summary[name] = check_ply(os.path.join(directory, name), chk, use_vtk, dims)
    return summary


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ply", action="append", default=[], help="PLY file to check")
    parser.add_argument("--h5", help="gradients.h5 file to check")
    parser.add_argument("--expect-json", help="expected contents of --ply (first) and --h5")
    parser.add_argument("--dir", help="output folder of a run to check")
    parser.add_argument("--no-vtk", action="store_true",
                        help="skip the VTK passes (vtkPLYReader, vtkHDFReader)")
    args = parser.parse_args(argv)
    if not (args.ply or args.h5 or args.dir):
        parser.error("give --ply, --h5 or --dir")
    expect = {}
    if args.expect_json:
        with open(args.expect_json) as f:
            expect = json.load(f)
    tol = float(expect.get("tolerance", 1e-6))
    if not math.isfinite(tol) or tol < 0:
        parser.error("tolerance must be a finite non-negative number")

    chk = Checker()
    report = {}
    for i, path in enumerate(args.ply):
        report.setdefault("ply", []).append(
            check_ply(path, chk, not args.no_vtk, None,
                      expect.get("ply") if i == 0 and "ply" in expect else None, tol))
    if args.h5:
        report["h5"] = check_h5(args.h5, chk, expect.get("h5"), tol, not args.no_vtk)
    if args.dir:
        report["dir"] = check_dir(args.dir, chk, not args.no_vtk)
    report["problems"] = chk.problems
    report["ok"] = not chk.problems
    json.dump(report, sys.stdout, indent=1, default=str)
    sys.stdout.write("\n")
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
