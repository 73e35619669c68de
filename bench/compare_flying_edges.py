#!/usr/bin/env python3
"""sharpct's mesh (--write mesh) against VTK's vtkFlyingEdges3D on the same volumes, measured
against the analytic surface (bench/README.md, "Mesh against Flying Edges").

usage: bench/compare_flying_edges.py BUILD_DIR WORK_DIR

Volumes: the synthetic tilted cube and flange (`sharpct synth`, defaults), a sphere distance
field (written here), and a rotated box phantom (`sharpct phantom box`, CT-like: PSF blur and
noise). Per mesh: triangle count; back-facing triangles (more than 90 degrees off the true normal at their
centroid); mesh vertices' distance to the true surface (mean, max, in
voxels: the smallest spacing); and along true edges (triangle centroids within one voxel of
one), the angle between each triangle's normal and the nearest true face normal (polyhedral
parts only: cube and box). The true surface comes from build/bench/surface_distance (the
synthetic field's value, the phantom part's exact CSG distance).
"""
import json
import os
import subprocess
import sys

import numpy as np
import vtk
from vtk.util.numpy_support import numpy_to_vtk, vtk_to_numpy

SPHERE_DIMS, SPHERE_RADIUS, SPHERE_CENTRE = 64, 20.0, np.array([31.3, 32.1, 30.7])
BOX_ARGS = ("64,64,64", "1,2,3", "37")


def read_nrrd(path):
    """(array z,y,x float64, spacing, origin) of the raw little-endian NRRDs sharpct writes."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"\n\n") + 2
    fields = {}
    for line in data[:end].decode().splitlines():
        if ": " in line and not line.startswith("#"):
            k, v = line.split(": ", 1)
            fields[k] = v
    sizes = [int(s) for s in fields["sizes"].split()]
    dtype = {"float": "<f4", "unsigned short": "<u2", "double": "<f8"}[fields["type"]]
    directions = [[float(x) for x in d.strip("()").split(",")] for d in fields["space directions"].split()]
    spacing = [float(np.linalg.norm(d)) for d in directions]
    origin = [float(x) for x in fields["space origin"].strip("()").split(",")]
    a = np.frombuffer(data[end:], dtype=dtype, count=sizes[0] * sizes[1] * sizes[2])
    return a.reshape(sizes[2], sizes[1], sizes[0]).astype(np.float64), spacing, origin


def write_sphere(path):
    n = SPHERE_DIMS
    z, y, x = np.mgrid[0:n, 0:n, 0:n].astype(np.float64)
    f = np.sqrt((x - SPHERE_CENTRE[0]) ** 2 + (y - SPHERE_CENTRE[1]) ** 2 + (z - SPHERE_CENTRE[2]) ** 2) - SPHERE_RADIUS
    header = ("NRRD0004\ntype: float\ndimension: 3\nspace dimension: 3\nsizes: %d %d %d\n"
              "space directions: (1,0,0) (0,1,0) (0,0,1)\nkinds: domain domain domain\nendian: little\n"
              "encoding: raw\nspace origin: (0,0,0)\nisovalue:=0\n\n") % (n, n, n)
    with open(path, "wb") as out:
        out.write(header.encode())
        out.write(f.astype("<f4").tobytes())


def flying_edges(volume, spacing, origin, isovalue):
    image = vtk.vtkImageData()
    nz, ny, nx = volume.shape
    image.SetDimensions(nx, ny, nz)
    image.SetSpacing(*spacing)
    image.SetOrigin(*origin)
    image.GetPointData().SetScalars(numpy_to_vtk(volume.ravel(), deep=True))
    fe = vtk.vtkFlyingEdges3D()
    fe.SetInputData(image)
    fe.SetValue(0, isovalue)
    fe.ComputeNormalsOff()
    fe.Update()
    return polydata_arrays(fe.GetOutput())


def polydata_arrays(pd):
    points = vtk_to_numpy(pd.GetPoints().GetData()).astype(np.float64)
    polys = vtk_to_numpy(pd.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    return points, polys


def sharpct_mesh(build, volume, out):
    subprocess.run([os.path.join(build, "sharpct"), "run", volume, "-o", out, "--write", "mesh",
                    "--mesh-format", "vtp", "-q"], check=True)
    r = vtk.vtkXMLPolyDataReader()
    r.SetFileName(os.path.join(out, "mesh.vtp"))
    r.Update()
    with open(os.path.join(out, "summary.json")) as f:
        isovalue = json.load(f)["isovalue"]
    return polydata_arrays(r.GetOutput()), isovalue


def true_surface(build, work, kind, points):
    """(signed distance mm, unit normal) of the analytic surface at each point."""
    src, dst = os.path.join(work, "points.f64"), os.path.join(work, "truth.f64")
    points.astype("<f8").tofile(src)
    subprocess.run([os.path.join(build, "bench", "surface_distance")] + kind + [src, dst], check=True)
    t = np.fromfile(dst, dtype="<f8").reshape(-1, 4)
    return t[:, 0], t[:, 1:]


def segment_distance(p, a, b):
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def cube_truth(dims=100, axis=(1.0, 1.0, 1.0)):
    """Face normals and edges of the synthetic tilted cube (synth.hpp's frame, as tests/mesh_test.cpp)."""
    w = np.array(axis) / np.linalg.norm(axis)
    e = int(np.argmin(np.abs(w)))
    ue = -w[e] * w
    ue[e] += 1.0
    u = ue / np.linalg.norm(ue)
    v = np.cross(w, u)
    extent = dims - 1.0
    centre = np.full(3, extent / 2)
    a = 0.55 * (extent / 2 - 8.0)
    corner = lambda b: centre + a * ((1 if b & 1 else -1) * u + (1 if b & 2 else -1) * v + (1 if b & 4 else -1) * w)
    edges = [(corner(b), corner(b | (1 << d))) for b in range(8) for d in range(3) if not b & (1 << d)]
    return np.array([u, v, w]), edges


def box_truth(work):
    with open(os.path.join(work, "box.truth.json")) as f:
        truth = json.load(f)
    edges = []
    for edge in truth["edges"]:
        pts = np.array(edge["points"])
        edges += [(pts[i], pts[i + 1]) for i in range(len(pts) - 1)]
    # The box's face normals: the edges' directions (every face normal is the direction of
    # the box's edges along it).
    dirs = []
    for edge in truth["edges"]:
        pts = np.array(edge["points"])
        d = pts[-1] - pts[0]
        d /= np.linalg.norm(d)
        if all(abs(abs(d @ x) - 1) > 1e-6 for x in dirs):
            dirs.append(d)
    return np.array(dirs), edges


def back_facing(points, polys, normal_at):
    """Triangles whose normal is more than 90 degrees off the true normal at their centroid,
    with each mesh's own orientation convention (the majority's sign)."""
    a, b, c = points[polys[:, 0]], points[polys[:, 1]], points[polys[:, 2]]
    n = np.cross(b - a, c - a)
    d = np.sum(n * normal_at((a + b + c) / 3), axis=1)
    return int(min((d < 0).sum(), (d > 0).sum()))


def measure(points, polys, distance, voxel, back, faces=None, edges=None):
    row = {"triangles": int(len(polys)), "dist_mean": float(np.mean(np.abs(distance)) / voxel),
           "dist_max": float(np.max(np.abs(distance)) / voxel), "back": back}
    if faces is not None:
        a, b, c = points[polys[:, 0]], points[polys[:, 1]], points[polys[:, 2]]
        n = np.cross(b - a, c - a)
        area = np.linalg.norm(n, axis=1)
        ok = area > 0
        n = n[ok] / area[ok, None]
        centroid = ((a + b + c) / 3)[ok]
        near = np.full(len(centroid), np.inf)
        for ea, eb in edges:
            near = np.minimum(near, segment_distance(centroid, ea, eb))
        along = near <= voxel
        cosine = np.max(np.abs(n[along] @ faces.T), axis=1)
        angle = np.degrees(np.arccos(np.clip(cosine, -1, 1)))
        row.update({"edge_triangles": int(along.sum()), "normal_err_mean": float(angle.mean()),
                    "normal_err_max": float(angle.max()), "over_10deg": float((angle > 10).mean())})
    return row


def main():
    build, work = os.path.abspath(sys.argv[1]), os.path.abspath(sys.argv[2])
    os.makedirs(work, exist_ok=True)
    sharpct = os.path.join(build, "sharpct")
    cases = []
    for name in ("cube", "flange"):
        path = os.path.join(work, name + ".nrrd")
        subprocess.run([sharpct, "synth", name, "-o", path, "--no-exact"], check=True, capture_output=True)
        vol, sp, org = read_nrrd(path)
        dims = ",".join(str(s) for s in reversed(vol.shape))
        cases.append((name, path, ["synth", name, dims]))
    sphere = os.path.join(work, "sphere.nrrd")
    write_sphere(sphere)
    cases.append(("sphere", sphere, None))
    box = os.path.join(work, "box.nrrd")
    subprocess.run([sharpct, "phantom", "box", "-o", box, "--dims", BOX_ARGS[0], "--axis", BOX_ARGS[1],
                    "--angle", BOX_ARGS[2]], check=True, capture_output=True)
    cases.append(("box phantom", box, ["phantom", "box"] + list(BOX_ARGS)))

    rows = []
    for name, path, kind in cases:
        vol, sp, org = read_nrrd(path)
        voxel = min(sp)
        (sp_points, sp_polys), iso = sharpct_mesh(build, path, os.path.join(work, name.replace(" ", "_") + "-out"))
        fe_points, fe_polys = flying_edges(vol, sp, org, iso)
        faces = edges = None
        if name == "cube":
            faces, edges = cube_truth()
        elif name == "box phantom":
            faces, edges = box_truth(work)
        for method, points, polys in (("Flying Edges", fe_points, fe_polys), ("sharpct mesh", sp_points, sp_polys)):
            if kind is None:
                distance = np.linalg.norm(points - SPHERE_CENTRE, axis=1) - SPHERE_RADIUS
                normal_at = lambda p: p - SPHERE_CENTRE
            else:
                distance, _ = true_surface(build, work, kind, points)
                normal_at = lambda p, kind=kind: true_surface(build, work, kind, p)[1]
            back = back_facing(points, polys, normal_at)
            rows.append((name, method, measure(points, polys, distance, voxel, back, faces, edges)))

    print("| volume | mesh | triangles | back-facing | vertex distance mean / max (voxel) | "
          "triangles along true edges | normal error there mean / max (deg) | share > 10 deg |")
    print("|---|---|---|---|---|---|---|---|")
    for name, method, r in rows:
        edge = ("%d | %.2f / %.1f | %.1f %%" % (r["edge_triangles"], r["normal_err_mean"], r["normal_err_max"],
                                                 100 * r["over_10deg"])) if "edge_triangles" in r else "— | — | —"
        print("| %s | %s | %d | %d | %.4f / %.3f | %s |" % (name, method, r["triangles"], r["back"], r["dist_mean"],
                                                        r["dist_max"], edge))


if __name__ == "__main__":
    main()
