#!/usr/bin/env python3
"""A preview of a sharpct run, to open without ParaView: one PNG with the sharp features over
three orthogonal slices of the volume (z, y and x through the features' middle) and a 3-D view
of the mesh (mesh.ply of `--write mesh`, a subsample of its triangles) with the features on it.
Edge features are green, corners red. Needs numpy and matplotlib (Debian's python3-numpy,
python3-matplotlib); not needed to build or test sharpct.

    /usr/bin/python3 scripts/plot_features.py DIR preview.png [--volume FILE]

DIR is the run's output folder (features.ply and summary.json; mesh.ply, else vertices.ply,
for the 3-D view). The volume is FILE, else summary.json's input; NRRD (raw or gzip) is read
here, other formats go through `sharpct convert FILE out.nrrd` first. Without a readable volume
the slice panels show the features alone.
"""
import argparse
import gzip
import json
import os
import sys

import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

PLY_SIZES = {"char": "i1", "uchar": "u1", "short": "<i2", "ushort": "<u2", "int": "<i4",
             "uint": "<u4", "float": "<f4", "double": "<f8"}
NRRD_TYPES = {"uchar": "u1", "unsigned char": "u1", "uint8": "u1", "char": "i1", "int8": "i1",
              "signed char": "i1", "short": "i2", "int16": "i2", "signed short": "i2",
              "ushort": "u2", "unsigned short": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "unsigned int": "u4", "uint32": "u4", "float": "f4", "double": "f8"}
SLAB_VOXELS = 2.0          # features this close to a slice are drawn on it
MAX_TRIANGLES = 40000      # the 3-D view draws at most this many (every k-th triangle)
FIGURE_INCHES, DPI = 10, 100  # 1000 x 1000 pixels, four panels of 500 x 500


def read_ply(path):
    """Vertex records (a numpy structured array) and, when the file has faces, an (n, 3) array
    of vertex indices, of a binary little-endian PLY as sharpct writes it."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    elements = []
    for line in header:
        words = line.split()
        if words[:1] == ["element"]:
            elements.append((words[1], int(words[2]), []))
        elif words[:1] == ["property"]:
            elements[-1][2].append(words[1:])
    vertices, faces, at = None, None, end
    for name, count, props in elements:
        if name == "vertex":
            dtype = np.dtype([(p[-1], PLY_SIZES[p[0]]) for p in props])
            vertices = np.frombuffer(data, dtype=dtype, count=count, offset=at)
            at += count * dtype.itemsize
        elif name == "face":  # sharpct's: uchar 3, then three int indices, per face
            record = np.dtype([("n", "u1"), ("v", "<i4", (3,))])
            faces = np.frombuffer(data, dtype=record, count=count, offset=at)["v"]
            at += count * record.itemsize
    return vertices, faces


def read_nrrd(path):
    """The samples of a NRRD file (raw or gzip, attached or detached data) as a (z, y, x) array."""
    with open(path, "rb") as f:
        blob = f.read()
    split = blob.find(b"\n\n")
    fields = {}
    for line in blob[:split].decode("latin-1").splitlines()[1:]:
        if ":" in line and not line.startswith("#"):
            key, value = line.split(":", 1)
            fields[key.strip().lower()] = value.strip().lstrip("=").strip()
    sizes = [int(s) for s in fields["sizes"].split()]
    dtype = np.dtype(NRRD_TYPES[fields["type"].lower()])
    if dtype.itemsize > 1:
        dtype = dtype.newbyteorder("<" if fields.get("endian", "little") == "little" else ">")
    if "data file" in fields:
        with open(os.path.join(os.path.dirname(path), fields["data file"]), "rb") as f:
            payload = f.read()
    else:
        payload = blob[split + 2:]
    encoding = fields.get("encoding", "raw")
    if encoding in ("gzip", "gz"):
        payload = gzip.decompress(payload)
    elif encoding != "raw":
        raise ValueError(f"NRRD encoding '{encoding}' is not read here")
    count = int(np.prod(sizes))
    samples = np.frombuffer(payload, dtype=dtype, count=count, offset=len(payload) - count * dtype.itemsize)
    return samples.reshape(sizes[::-1])


def load_volume(folder, summary, volume):
    """(samples (z, y, x), spacing, origin, directions) of the input, or None with a reason."""
    path = volume or summary.get("input", "")
    candidates = [path, os.path.join(folder, path), os.path.join(os.path.dirname(os.path.abspath(folder)), path)]
    path = next((p for p in candidates if p and os.path.isfile(p)), None)
    if path is None:
        return None, "volume not found (pass --volume FILE)"
    if not path.lower().endswith(".nrrd"):
        return None, f"{os.path.basename(path)}: only NRRD is read here (sharpct convert it)"
    try:
        samples = read_nrrd(path)
    except (OSError, ValueError, KeyError) as e:
        return None, f"{os.path.basename(path)}: {e}"
    if list(samples.shape[::-1]) != list(summary["dims"]):
        return None, f"{os.path.basename(path)}: not the run's grid"
    return samples, None


def grid_frame(points, summary):
    """World positions (mm) as mm along the grid's axes from its origin: D^T (p - origin)."""
    d = np.array(summary.get("directions", np.eye(3).tolist()), dtype=float)  # rows: axes' world vectors
    return (points - np.array(summary["origin"], dtype=float)) @ d.T


def xyz(records):
    return np.stack([records["x"], records["y"], records["z"]], axis=1).astype(float)


def draw_features(ax, points, types, keep, axes):
    for t, colour, size in ((2, "tab:green", 10), (3, "red", 40)):
        p = points[keep & (types == t)]
        ax.scatter(p[:, axes[0]], p[:, axes[1]], s=size, c=colour, edgecolors="k" if t == 3 else "none",
                   linewidths=0.5, zorder=3)


def slice_panels(fig, summary, samples, reason, points, types):
    """Panels 1-3: the slices through the features' median, features within SLAB_VOXELS."""
    spacing = np.array(summary["spacing"], dtype=float)
    dims = np.array(summary["dims"])
    grid = grid_frame(points, summary) if len(points) else np.zeros((0, 3))
    centre = np.median(grid, axis=0) if len(grid) else (dims - 1) * spacing / 2
    index = np.clip(np.rint(centre / spacing).astype(int), 0, dims - 1)
    for panel, (normal, axes, name) in enumerate(((2, (0, 1), "z"), (1, (0, 2), "y"), (0, (1, 2), "x"))):
        ax = fig.add_subplot(2, 2, panel + 1)
        extent = [-0.5 * spacing[axes[0]], (dims[axes[0]] - 0.5) * spacing[axes[0]],
                  -0.5 * spacing[axes[1]], (dims[axes[1]] - 0.5) * spacing[axes[1]]]
        if samples is not None:
            plane = np.take(samples, index[normal], axis=2 - normal).astype(float)
            ax.imshow(plane, cmap="gray", origin="lower", extent=extent, interpolation="nearest")
            iso = summary.get("isovalue")
            if iso is not None and plane.min() < iso < plane.max():  # the isosurface's trace
                u = (np.arange(plane.shape[1])) * spacing[axes[0]]
                w = (np.arange(plane.shape[0])) * spacing[axes[1]]
                ax.contour(u, w, plane, levels=[iso], colors="gold", linewidths=0.8)
        else:
            ax.set_facecolor("0.85")
            ax.text(0.5, 0.02, reason, transform=ax.transAxes, ha="center", fontsize=8)
        near = np.abs(grid[:, normal] - index[normal] * spacing[normal]) <= SLAB_VOXELS * spacing[normal]
        draw_features(ax, grid, types, near, axes)
        ax.set_xlim(extent[:2])
        ax.set_ylim(extent[2:])
        ax.set_aspect("equal")
        ax.set_title(f"{name} = {index[normal] * spacing[normal]:.3g} mm (index {index[normal]}): "
                     f"{int(near.sum())} features", fontsize=9)
        ax.set_xlabel(f"{'xyz'[axes[0]]} (mm)", fontsize=8)
        ax.set_ylabel(f"{'xyz'[axes[1]]} (mm)", fontsize=8)
        ax.tick_params(labelsize=7)


def mesh_panel(fig, folder, points, types):
    """Panel 4: a subsample of mesh.ply's triangles, shaded by their normals, or the isosurface
    vertices where there is no mesh, with the features."""
    ax = fig.add_subplot(2, 2, 4, projection="3d")
    lo, hi = (points.min(axis=0), points.max(axis=0)) if len(points) else (np.zeros(3), np.ones(3))
    title = "features"
    if os.path.isfile(os.path.join(folder, "mesh.ply")):
        verts, faces = read_ply(os.path.join(folder, "mesh.ply"))
        v = xyz(verts)
        step = max(1, -(-len(faces) // MAX_TRIANGLES))
        tri = v[faces[::step]]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)
        light = np.clip(np.abs(normal @ np.array([0.4, -0.5, 0.77])), 0.15, 1.0)
        colours = plt.cm.Blues(0.35 + 0.6 * light)
        ax.add_collection3d(Poly3DCollection(tri, facecolors=colours, edgecolors="none", alpha=0.55))
        lo, hi = v.min(axis=0), v.max(axis=0)
        title = f"mesh: {len(faces)} triangles" + (f" (every {step}th drawn)" if step > 1 else "")
    elif os.path.isfile(os.path.join(folder, "vertices.ply")):
        verts, _ = read_ply(os.path.join(folder, "vertices.ply"))
        v = xyz(verts)[:: max(1, len(verts) // 20000)]
        ax.scatter(v[:, 0], v[:, 1], v[:, 2], s=0.3, c="0.6", alpha=0.3, linewidths=0)
        lo, hi = v.min(axis=0), v.max(axis=0)
        title = f"isosurface vertices ({len(verts)}; no mesh.ply)"
    for t, colour, size in ((2, "tab:green", 8), (3, "red", 40)):
        p = points[types == t]
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=size, c=colour, depthshade=False,
                   edgecolors="k" if t == 3 else "none", label=f"{'edge' if t == 2 else 'corner'} ({len(p)})")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(np.maximum(hi - lo, 1e-9 + 0.02 * (hi - lo).max()))
    ax.view_init(elev=22, azim=-58)
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper left", fontsize=7)
    ax.tick_params(labelsize=6)


def preview(folder, out, volume=None):
    with open(os.path.join(folder, "summary.json")) as f:
        summary = json.load(f)
    features, _ = read_ply(os.path.join(folder, "features.ply"))
    points, types = xyz(features), np.asarray(features["type"])
    samples, reason = load_volume(folder, summary, volume)
    fig = plt.figure(figsize=(FIGURE_INCHES, FIGURE_INCHES), dpi=DPI)
    slice_panels(fig, summary, samples, reason, points, types)
    mesh_panel(fig, folder, points, types)
    fig.suptitle(f"{os.path.basename(summary.get('input', folder))}: {len(points)} features "
                 f"(isovalue {summary.get('isovalue', float('nan')):.4g})", fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=DPI)
    plt.close(fig)


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", help="the run's output folder")
    parser.add_argument("out", help="the PNG to write")
    parser.add_argument("--volume", help="the input volume (default: summary.json's input)")
    args = parser.parse_args(argv)
    preview(args.folder, args.out, args.volume)


if __name__ == "__main__":
    main(sys.argv[1:])
