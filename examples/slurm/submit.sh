#!/bin/bash
# Queue a sharded sharpct run on Slurm: N array tasks, then the merge once all succeeded.
#
#   examples/slurm/submit.sh N INPUT OUTDIR [sharpct run options...]
#
# Every task reads its planes of INPUT (plus a halo of a few dozen planes) and the sample
# planes the run's defaults come from; OUTDIR must be on a file system every node sees.
set -euo pipefail
usage="usage: $0 N INPUT OUTDIR [sharpct run options]"
n=${1:?$usage}
in=${2:?$usage}
out=${3:?$usage}
shift 3
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$out/parts"
job=$(sbatch --parsable --array="1-$n" "$here/sharpct-shard.sbatch" "$in" "$out" "$@")
sbatch --parsable --dependency="afterok:${job%%;*}" "$here/sharpct-merge.sbatch" "$out" "$n"
