#!/usr/bin/env bash
# How this session ran the remaining sweeps: two single-worker streams so both cores stay busy
# (each sweep resumes interrupted runs and skips finished ones).
set -u
cd "$(dirname "$0")/../../.."
source .venv/bin/activate
S=benchmarks/results/2026-12-12-first-study
run() { python -m benchmarks run --sweep "$S/$1" --workers 1 --threads 1; }
python -m benchmarks run --sweep $S/bb-trpl-boxpush-hopper.toml --workers 2
( run et-hopper.toml ) &
( run et-boxpush.toml; run et.toml; run model-free.toml ) &
wait
python -m benchmarks run --sweep $S/ppo.toml --workers 2
python -m benchmarks run --sweep $S/sac.toml --workers 2
