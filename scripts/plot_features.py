#!/usr/bin/env python3
"""Render a sharpct output folder as a PNG: isosurface vertices grey, sparse edge features
green, corners red. Needs Debian's python3-matplotlib (not needed to build or test sharpct).

    /usr/bin/python3 scripts/plot_features.py sharpct-out picture.png
"""
import sys
import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

RECORD = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("type", "u1"),
                   ("dx", "<f4"), ("dy", "<f4"), ("dz", "<f4"),
                   ("ci", "<i4"), ("cj", "<i4"), ("ck", "<i4"), ("gradients", "u1")])


def read_ply(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    count = int([l for l in data[:end].decode().splitlines() if l.startswith("element vertex")][0].split()[2])
    return np.frombuffer(data[end:], dtype=RECORD, count=count)


def main(folder, out):
    feats = read_ply(f"{folder}/features.ply")
    fig = plt.figure(figsize=(7, 7), dpi=110)
    ax = fig.add_subplot(projection="3d")
    try:
        verts = read_ply(f"{folder}/vertices.ply")
        smooth = verts[verts["type"] == 1][::3]
        ax.scatter(smooth["x"], smooth["y"], smooth["z"], s=0.3, c="0.75", alpha=0.25, linewidths=0)
    except FileNotFoundError:
        pass
    for t, colour, label in ((2, "tab:green", "edge"), (3, "red", "corner")):
        p = feats[feats["type"] == t]
        ax.scatter(p["x"], p["y"], p["z"], s=14 if t == 2 else 60, c=colour, label=f"{label} ({len(p)})",
                   depthshade=False, edgecolors="k" if t == 3 else "none")
    ax.set_xlabel("x (mm)"); ax.set_ylabel("y (mm)"); ax.set_zlabel("z (mm)")
    ax.legend(loc="upper left")
    ax.view_init(elev=22, azim=-58)
    ax.set_box_aspect((np.ptp(feats["x"]), np.ptp(feats["y"]), np.ptp(feats["z"])))
    fig.tight_layout()
    fig.savefig(out)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
