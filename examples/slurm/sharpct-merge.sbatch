#!/bin/bash
# The merge of a sharded sharpct run: joins OUTDIR/parts/1 .. OUTDIR/parts/N into the run's
# outputs in OUTDIR (features.ply, vertices.ply, gradients.h5, summary.json). Queued by
# submit.sh to start after every shard succeeded.
#
#   sbatch --dependency=afterok:JOBID sharpct-merge.sbatch OUTDIR N
#
#SBATCH --job-name=sharpct-merge
#SBATCH --cpus-per-task=1
#SBATCH --mem=4G
set -euo pipefail
usage="usage: sbatch $0 OUTDIR N"
out=${1:?$usage}
n=${2:?$usage}
parts=()
for ((i = 1; i <= n; ++i)); do parts+=("$out/parts/$i"); done
exec "${SHARPCT:-sharpct}" merge "${parts[@]}" -o "$out"
