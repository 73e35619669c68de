"""Checks scripts/plot_features.py: a run with --write features,mesh, its preview PNG of the
expected size, with something drawn in each of the four panels.

usage: preview_check.py SHARPCT WORKDIR
Exits 77 (ctest: skipped), saying why, where numpy or matplotlib cannot be imported.
"""
import os
import subprocess
import sys

try:
    import numpy as np
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.image as mpimg
except ImportError as e:  # pragma: no cover - depends on the machine
    print(f"SKIPPED: the preview needs numpy and matplotlib ({e}); install python3-matplotlib")
    sys.exit(77)

SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "scripts", "plot_features.py")


def drawn_share(quadrant):
    """Share of a panel's pixels that are neither white nor the near-white figure background."""
    rgb = quadrant[..., :3]
    return float(np.mean(np.any(rgb < 0.9, axis=-1)))


def main(sharpct, work):
    os.makedirs(work, exist_ok=True)
    volume, out, png = (os.path.join(work, n) for n in ("cube.nrrd", "out", "preview.png"))
    subprocess.run([sharpct, "synth", "cube", "-o", volume, "--dims", "40,40,40", "--no-exact"], check=True)
    subprocess.run([sharpct, "run", volume, "-o", out, "-q", "--write", "features,mesh"], check=True)
    if os.path.exists(png):
        os.remove(png)
    subprocess.run([sys.executable, SCRIPT, out, png], check=True)
    assert os.path.getsize(png) > 10000, f"{png}: {os.path.getsize(png)} bytes"
    image = mpimg.imread(png)
    assert image.shape[:2] == (1000, 1000), f"{png}: {image.shape}, expected 1000 x 1000"
    h, w = image.shape[0] // 2, image.shape[1] // 2
    # Inside each panel (clear of titles and tick labels): the slices' grey levels, the
    # features' dots and the mesh's triangles.
    for name, (r, c) in {"z slice": (0, 0), "y slice": (0, 1), "x slice": (1, 0), "mesh": (1, 1)}.items():
        inner = image[r * h + h // 4: r * h + 3 * h // 4, c * w + w // 4: c * w + 3 * w // 4]
        share = drawn_share(inner)
        assert share > 0.05, f"{name} panel: only {share:.1%} of its middle is drawn"
        panel = image[r * h:(r + 1) * h, c * w:(c + 1) * w, :3]
        green = int(np.sum(np.all(np.abs(panel - (0.17, 0.63, 0.17)) < 0.08, axis=-1)))
        assert green >= 20, f"{name} panel: {green} pixels of edge-feature green"
        print(f"{name}: {share:.0%} of the panel's middle drawn, {green} green pixels")
    print(f"ok: {png}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
