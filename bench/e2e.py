#!/usr/bin/env python3
"""End-to-end throughput driver: runs `sharpct run` on volumes, several times each, and prints
one table of medians (seconds per stage, total wall and CPU (user + system), Mvoxel/s, peak
RSS from /usr/bin/time -v), and for each case the single streaming pass baseline (`sharpct run
--single-pass`: read and central differences only, same threads and options, its runs
interleaved with the case's) and the ratio total / single pass.

    /usr/bin/python3 bench/e2e.py --sharpct build/sharpct --runs 3 \
        --case "flange:vol/flange.nrrd:" --case "flange-incore:vol/flange.nrrd:--in-core"

A case is NAME:INPUT:EXTRA-ARGS (EXTRA-ARGS split on spaces). Only the Python standard library.
"""
import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile


def run_once(sharpct, inp, extra, threads):
    out = tempfile.mkdtemp(prefix="sharpct-bench-")
    cmd = ["/usr/bin/time", "-v", sharpct, "run", inp, "-o", out, "-q"] + extra
    if "--threads" not in extra:
        cmd += ["--threads", str(threads)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{p.stderr}")
    rss_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr).group(1))
    wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", p.stderr).group(1)
    parts = [float(x) for x in wall.split(":")]
    seconds = sum(v * 60 ** (len(parts) - 1 - i) for i, v in enumerate(parts))
    cpu = sum(float(re.search(rf"{k} time \(seconds\): (\S+)", p.stderr).group(1))
              for k in ("User", "System"))
    summary = json.load(open(os.path.join(out, "summary.json")))
    shutil.rmtree(out)
    return seconds, rss_kb * 1024, summary, cpu


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sharpct", default="build/sharpct")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--case", action="append", required=True)
    ap.add_argument("--json", help="also write the rows as JSON here")
    a = ap.parse_args()
    rows = []
    for case in a.case:
        name, inp, extra = (case.split(":", 2) + ["", ""])[:3]
        extra = extra.split() if extra else []
        base_extra = [x for x in extra if x != "--in-core"] + ["--single-pass"]
        # Interleaved, so that a busy minute on a shared machine weighs on both alike.
        runs, base = [], []
        for _ in range(a.runs):
            runs.append(run_once(a.sharpct, inp, extra, a.threads))
            base.append(run_once(a.sharpct, inp, base_extra, a.threads))
        base_wall = statistics.median(r[0] for r in base)
        base_rss = statistics.median(r[1] for r in base)
        s = runs[len(runs) // 2][2]
        voxels = s["counts"]["voxels"]
        wall = statistics.median(r[0] for r in runs)
        rss = statistics.median(r[1] for r in runs)
        cpu = statistics.median(r[3] for r in runs)
        stages = {k: statistics.median(r[2]["seconds"].get(k, 0.0) for r in runs)
                  for k in s["seconds"]}
        rows.append({"case": name, "dims": "x".join(map(str, s["dims"])), "dtype": s["dtype"],
                     "engine": s["engine"]["mode"], "brick": s["engine"].get("brick"),
                     "threads": s["engine"]["threads"], "wall_s": wall, "cpu_s": cpu,
                     "mvoxel_per_s": voxels / wall / 1e6, "peak_rss_mib": rss / 2**20,
                     "stages_s": stages, "runs": a.runs,
                     "single_pass_s": base_wall, "single_pass_rss_mib": base_rss / 2**20,
                     "ratio": wall / base_wall})
    print(f"{'case':<18} {'dims':<15} {'dtype':<7} {'engine':<9} {'brick':<12} {'thr':>3} "
          f"{'wall s':>8} {'cpu s':>7} {'Mvox/s':>8} {'RSS MiB':>8} {'1pass s':>8} {'1pass MiB':>9} {'ratio':>6}"
          f"  stages (median s)")
    for r in rows:
        brick = ",".join(map(str, r["brick"])) if r["brick"] else "-"
        st = " ".join(f"{k}={v:.2f}" for k, v in r["stages_s"].items() if k != "total")
        print(f"{r['case']:<18} {r['dims']:<15} {r['dtype']:<7} {r['engine']:<9} {brick:<12} "
              f"{r['threads']:>3} {r['wall_s']:>8.2f} {r['cpu_s']:>7.2f} {r['mvoxel_per_s']:>8.2f} "
              f"{r['peak_rss_mib']:>8.1f} {r['single_pass_s']:>8.2f} {r['single_pass_rss_mib']:>9.1f} "
              f"{r['ratio']:>6.2f}  {st}")
    if a.json:
        json.dump(rows, open(a.json, "w"), indent=2)


if __name__ == "__main__":
    main()
