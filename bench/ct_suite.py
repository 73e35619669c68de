#!/usr/bin/env python3
"""Accuracy on simulated CT scans: the phantom suite of issue 14, scored against ground truth.

Makes each phantom with `sharpct phantom` (cached in the work folder), runs `sharpct run` with
every variant given (default: the defaults and the paper's exact algorithm), scores
features.ply with `sharpct score`, and prints a Markdown table per variant, the dihedral bins
and a summary against the targets (edge precision and recall >= 0.95, corner recall >= 0.90,
no feature on a fillet).

    bench/ct_suite.py [--sharpct build/sharpct] [--work /tmp/sharpct-ct] [--set tuning|heldout|all]
                      [--variant NAME=ARGS ...] [--cases REGEX] [--seed N] [--json out.json]
                      [--phantom-sharpct BINARY] [--random N [--random-seed S]]

`--seed N` makes every phantom with noise seed N instead of its own (each seed its own work
folder is best: the cache is keyed by case name): how much of a margin is the noise draw.
"""
import argparse
import hashlib
import re
import json
import os
import shlex
import subprocess
import sys
import time

# name: phantom arguments. The tuning set: the block and the bracket at rotations including
# the worst ones (faces far from every grid axis), PSF 0.6-1.2 voxel, noise 0.5-3 % of
# contrast, z up to 2.5x coarser, cupping and rings on and off.
TUNING = {
    "block-r123-p08-n15": "block --axis 1,2,3 --angle 37 --offset 0.3,0.2,0.1 --psf 0.8 --noise 0.015",
    "block-r110-p12-n30": "block --axis 1,1,0 --angle 30 --offset 0.1,0.4,0.3 --psf 1.2 --noise 0.03",
    "block-r211-p06-n05": "block --axis 2,-1,1 --angle 50 --offset 0.5,0.5,0.5 --psf 0.6 --noise 0.005",
    "block-r123-z25": "block --axis 1,2,3 --angle 37 --dims 160,160,64 --spacing 0.1,0.1,0.25 --psf 0.8 --noise 0.015",
    "bracket-r121-cup": "bracket --axis -1,2,1 --angle 65 --psf 0.9 --noise 0.02 --cupping 0.15 --rings 0.01",
    "block-aligned-p10-n20": "block --offset 0.37,0.21,0.45 --psf 1.0 --noise 0.02",
    "block-z45-cup": "block --axis 0,0,1 --angle 45 --psf 0.8 --noise 0.01 --cupping 0.1",
    "block-r111-p10-n25": "block --axis 1,1,1 --angle 54.7 --offset 0.2,0.7,0.4 --psf 1.0 --noise 0.025",
    "bracket-r321-z20": "bracket --axis 3,-2,1 --angle 23 --dims 160,160,80 --spacing 0.1,0.1,0.2 --psf 0.7 --noise 0.01",
    "block-r132-z15-cup": "block --axis 1,-3,2 --angle 71 --dims 160,160,107 --spacing 0.1,0.1,0.15 --psf 1.1 --noise 0.015 --cupping 0.2",
    "bracket-r010-p12-n30": "bracket --axis 0,1,0 --angle 40 --psf 1.2 --noise 0.03 --rings 0.02",
    "box-r122-z25": "box --axis 1,2,2 --angle 33 --dims 160,160,64 --spacing 0.1,0.1,0.25 --psf 0.8 --noise 0.02",
}
# Made differently, never used for tuning: correlated noise, float samples, an anisotropic
# PSF, a non-zero origin, other seeds and rotations.
HELDOUT = {
    "h-bracket-corr-float": "bracket --axis 2,1,-1 --angle 47 --psf 0.9 --noise 0.02 --noise-correlation 0.7 --dtype float --seed 7",
    "h-block-psfz-corr-z20": "block --axis -1,1,3 --angle 61 --dims 160,160,80 --spacing 0.1,0.1,0.2 --psf 0.75,0.75,1.0 --noise 0.012 --noise-correlation 0.5 --origin -5,3,10 --seed 11",
    "h-box-cup-rings": "box --axis 3,1,1 --angle 19 --psf 1.1 --noise 0.025 --cupping 0.1 --rings 0.01 --seed 5",
    "h-bracket-r111-z125": "bracket --axis 1,1,1 --angle 120 --dims 160,160,128 --spacing 0.1,0.1,0.125 --psf 0.65 --noise 0.008 --seed 3",
}
TARGETS = {"edge_precision": 0.95, "edge_recall": 0.95, "corner_recall": 0.90}


def random_cases(n, seed):
    """n phantoms drawn over the issue's ranges, independently of the suite above: any part
    (box 1/5, block 2/5, bracket 2/5), any rotation axis and angle 10-80 degrees, any sub-voxel
    offset, PSF 0.6-1.2 voxel, noise 0.5-3 %, z 1x (1/3), 1.25x, 1.5x, 2x, 2.5x (1/6 each),
    cupping (2/5), rings (3/10), correlated noise (3/10), float samples (3/10). Named
    r<seed>-<i>; the same seed gives the same cases."""
    import random
    rng = random.Random(seed)
    cases = {}
    for i in range(n):
        part = rng.choice(["box", "block", "block", "bracket", "bracket"])
        axis = ",".join("%.3f" % rng.uniform(-1, 1) for _ in range(3))
        angle = rng.uniform(10, 80)
        offset = ",".join("%.2f" % rng.random() for _ in range(3))
        psf, noise = rng.uniform(0.6, 1.2), rng.uniform(0.005, 0.03)
        zf = rng.choice([1, 1, 1.25, 1.5, 2, 2.5])
        args = (f"{part} --axis {axis} --angle {angle:.1f} --offset {offset} --psf {psf:.2f}"
                f" --noise {noise:.4f} --seed {1000 + i}")
        if zf != 1:
            args += f" --dims 160,160,{round(160 / zf)} --spacing 0.1,0.1,{0.1 * zf:.3f}"
        if rng.random() < 0.4:
            args += " --cupping %.2f" % rng.uniform(0.05, 0.2)
        if rng.random() < 0.3:
            args += " --rings %.3f" % rng.uniform(0.005, 0.02)
        if rng.random() < 0.3:
            args += " --noise-correlation %.2f" % rng.uniform(0.3, 0.8)
        if rng.random() < 0.3:
            args += " --dtype float"
        cases[f"r{seed}-{i}"] = args
    return cases


def passes(s):
    return all(s[k] >= v for k, v in TARGETS.items()) and s["fillet_features"] == 0


def groups(results, cases):
    """Cases meeting every target, by part and by how much coarser z is."""
    by = {}
    for name, args in cases.items():
        m = re.search(r"--spacing [\d.]+,[\d.]+,([\d.]+)", args)
        z = "z %gx" % round(float(m.group(1)) / 0.1, 2) if m else "z 1x"
        for key in (args.split()[0], z):
            ok, n = by.get(key, (0, 0))
            by[key] = (ok + passes(results[name]), n + 1)
    return ", ".join(f"{k} {ok}/{n}" for k, (ok, n) in sorted(by.items()))


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {r.stderr.strip()}")
    return r.stdout


def phantom(sharpct, work, name, args):
    """The case's volume and truth, made again unless the cached pair was made by this very
    binary (its SHA-256) from the same arguments (a sidecar records both)."""
    path = os.path.join(work, name + ".nrrd")
    stamp = path + ".made-by"
    with open(sharpct, "rb") as f:
        made_by = hashlib.sha256(f.read()).hexdigest() + "\n" + args + "\n"
    try:
        with open(stamp) as f:
            fresh = f.read() == made_by and os.path.exists(path)
    except OSError:
        fresh = False
    if not fresh:
        run([sharpct, "phantom"] + shlex.split(args) + ["-o", path])
        with open(stamp, "w") as f:
            f.write(made_by)
    return path, os.path.join(work, name + ".truth.json")


def score_case(sharpct, work, name, volume, truth, variant, extra):
    out = os.path.join(work, f"out-{variant}-{name}")
    t0 = time.time()
    run([sharpct, "run", volume, "-o", out, "-q"] + shlex.split(extra))
    seconds = time.time() - t0
    s = json.loads(run([sharpct, "score", "--truth", truth, os.path.join(out, "features.ply")]))
    s["seconds"] = seconds
    return s


def table(results, cases):
    lines = ["| case | edge P | edge R | R <100 | R 100-150 | corner P | corner R | fillet pts | p90 dist (vox) | s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name in cases:
        s = results[name]
        by = s.get("recall_by", {})
        lines.append("| {} | {:.3f} | {:.3f} | {} | {} | {:.3f} | {:.3f} | {} | {:.2f} | {:.1f} |".format(
            name, s["edge_precision"], s["edge_recall"],
            "{:.3f}".format(by["<100"]) if "<100" in by else "-",
            "{:.3f}".format(by["100-150"]) if "100-150" in by else "-",
            s["corner_precision"], s["corner_recall"], s["fillet_features"],
            s["edge_distance_voxels"]["p90"], s["seconds"]))
    return "\n".join(lines)


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sharpct", default=os.path.join(here, "..", "build", "sharpct"))
    ap.add_argument("--phantom-sharpct",
                    help="the binary that makes the phantoms (default: --sharpct); one whose "
                         "phantom code is the same keeps the cache when only the method changed")
    ap.add_argument("--work", default="/tmp/sharpct-ct")
    ap.add_argument("--set", default="all", choices=["tuning", "heldout", "all"])
    ap.add_argument("--variant", action="append", default=[],
                    help="NAME=ARGS for `sharpct run` (default: defaults and the paper's algorithm)")
    ap.add_argument("--cases", help="only the cases whose name matches this regex")
    ap.add_argument("--seed", type=int, help="every phantom's noise seed (default: the case's own)")
    ap.add_argument("--json", help="write every score here")
    ap.add_argument("--random", type=int, metavar="N",
                    help="instead of the suite, N phantoms drawn over the issue's ranges (random_cases)")
    ap.add_argument("--random-seed", type=int, default=1)
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    cases = {}
    if a.set in ("tuning", "all"):
        cases.update(TUNING)
    if a.set in ("heldout", "all"):
        cases.update(HELDOUT)
    if a.random:
        cases = random_cases(a.random, a.random_seed)
    if a.cases:
        cases = {n: args for n, args in cases.items() if re.search(a.cases, n)}
    if a.seed is not None:
        cases = {n: re.sub(r" --seed \d+", "", args) + f" --seed {a.seed}" for n, args in cases.items()}
    paper = os.path.join(here, "..", "configs", "paper.ini")
    variants = [v.split("=", 1) for v in a.variant] or [["default", ""], ["paper", f"--config {paper}"]]
    everything = {}
    for variant, extra in variants:
        results = {}
        for name, args in cases.items():
            volume, truth = phantom(a.phantom_sharpct or a.sharpct, a.work, name, args)
            results[name] = score_case(a.sharpct, a.work, name, volume, truth, variant, extra)
        everything[variant] = results
        print(f"\n### {variant}: `sharpct run {extra}`\n")
        print(table(results, cases))
        passed = [n for n in cases if passes(results[n])]
        print(f"\n{len(passed)} of {len(cases)} cases meet every target"
              f" (edge P, R >= 0.95, corner R >= 0.90, no fillet feature): {groups(results, cases)}.")
        sys.stdout.flush()
    if a.json:
        with open(a.json, "w") as f:
            json.dump(everything, f, indent=1)


if __name__ == "__main__":
    main()
