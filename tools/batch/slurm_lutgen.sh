#!/bin/bash
# Slurm array job: one LUT shard per array task (`rodyman lutgen --shards N --shard I`).
#
#   SHARDS=64 sbatch --array=0-63 tools/batch/slurm_lutgen.sh
#   sbatch --dependency=afterok:<JOBID> --wrap \
#     "rodyman lutgen merge lut-shards/merged.lut lut-shards/shard*.lut"
#
# The array range must be 0..SHARDS-1. Each task writes OUTDIR/shardI.lut and keeps its
# checkpoint OUTDIR/shardI.ckpt next to it: a preempted or requeued task resumes where it stopped
# (OUTDIR must be on a file system shared by the nodes). Shards are deterministic: rerunning one
# gives the same bits.
#SBATCH --job-name=rodyman-lutgen
#SBATCH --cpus-per-task=2
#SBATCH --mem=2G
#SBATCH --time=24:00:00
#SBATCH --requeue
#SBATCH --output=lutgen_%A_%a.log
set -euo pipefail

SHARDS=${SHARDS:?set SHARDS to the array size}
SCENARIO=${SCENARIO:-tools/scenarios/chapter.toml}
STATES=${STATES:-10}
OUTDIR=${OUTDIR:-$PWD/lut-shards}
RODYMAN=${RODYMAN:-rodyman}
I=${SLURM_ARRAY_TASK_ID:?run as an array job}

mkdir -p "$OUTDIR"
# The solver uses rayon; give it exactly the CPUs Slurm granted.
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
exec "$RODYMAN" lutgen \
  --scenario "$SCENARIO" \
  --shards "$SHARDS" --shard "$I" \
  --states "$STATES" \
  --out "$OUTDIR/shard$I.lut" \
  --checkpoint "$OUTDIR/shard$I.ckpt"
