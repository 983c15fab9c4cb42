#!/bin/bash
# The runs of this folder, one at a time (the machine is shared): bash benchmarks/results/2026-12-15-et-options/run.sh
# Base: the tuning study's configuration C (benchmarks/results/2026-12-15-et-tuning) on a
# reduced budget: 200 seed episodes, 500 pretraining updates, 200 iterations (8e4 env steps).
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
OUT=benchmarks/results/2026-12-15-et-options
BASE="--task ET/Reacher5d-sparse-episodic-v0 --seed 100 --env-steps 80000 --n-seed 200 --n-pretrain 500 --eval-every 20 --threads 1 --model.d-model 64 --model.dim-feedforward 256 --model.n-blocks 2 --model.time-patch 10 --model-lr 1e-3 --model.max-grad-norm 1.0"
export MUJOCO_GL=egl
declare -A EXTRA=(
  [base]=""
  [mlp-weights]="--model.architecture mlp-weights"
  [paper-units]="--policy-return-units paper"
  [ensemble-3]="--model.ensemble-size 3"
  [mlp-trajectory]="--model.architecture mlp-trajectory"
  [half-life-100]="--sample-half-life 100"
  [ema-cov-0.9]="--ema-decay-cov 0.9"
)
for run in base mlp-weights paper-units ensemble-3 mlp-trajectory half-life-100 ema-cov-0.9; do
  [ -f "$OUT/$run/summary.json" ] && continue
  resume=""; [ -f "$OUT/$run/checkpoint.pt" ] && resume="--resume"
  # shellcheck disable=SC2086
  nice -n 10 .venv/bin/et-train $BASE ${EXTRA[$run]} --out "$OUT/$run" $resume
done
.venv/bin/python "$OUT/summarise.py"
