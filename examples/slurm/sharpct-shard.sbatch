#!/bin/bash
# One shard of a sharpct run, as a task of a Slurm job array: task I of the array computes
# shard I of N (N = the array's size) into OUTDIR/parts/I. Submit with submit.sh, which also
# queues the merge after the last task.
#
#   sbatch --array=1-8 sharpct-shard.sbatch INPUT OUTDIR [sharpct run options...]
#
#SBATCH --job-name=sharpct-shard
#SBATCH --cpus-per-task=8
#SBATCH --mem=8G
#SBATCH --signal=TERM@60
set -euo pipefail
usage="usage: sbatch --array=1-N $0 INPUT OUTDIR [sharpct run options]"
in=${1:?$usage}
out=${2:?$usage}
shift 2
: "${SLURM_ARRAY_TASK_ID:?not a task of a job array: $usage}"
first=${SLURM_ARRAY_TASK_MIN:-1}
last=${SLURM_ARRAY_TASK_MAX:?not a task of a job array: $usage}
i=$((SLURM_ARRAY_TASK_ID - first + 1))
n=$((last - first + 1))
# The memory limit follows what Slurm grants the task, when it says.
limit=()
if [[ -n "${SLURM_MEM_PER_NODE:-}" ]]; then limit=(--memory-limit "$((SLURM_MEM_PER_NODE * 9 / 10))M"); fi
exec "${SHARPCT:-sharpct}" run "$in" --shard "$i/$n" -o "$out/parts/$i" \
    --threads "${SLURM_CPUS_PER_TASK:-0}" "${limit[@]}" "$@"
