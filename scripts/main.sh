#!/usr/bin/env bash
# The README's main job: set up .venv if needed, then train the Episode Transformer on
# ET/Reacher5d-sparse-episodic-v0 with a small budget and show the result.
#
# Extra arguments go to et-train (e.g. --seed 3, --env-steps 400000, --resume).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-env.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
.venv/bin/et-train --task ET/Reacher5d-sparse-episodic-v0 --env-steps 200000 \
  --eval-every 100 --out runs/main --resume "$@"
