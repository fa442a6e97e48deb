#!/usr/bin/env bash
# The GPU benchmark pass behind docs/performance.md, one call on one card. Writes logs and
# JSON under $OUT (default ./bench-out). Usage: bash experiments/gpu/bench_all.sh [part ...]
# parts: updates scoring split overhead profile e2e maze locomotion population (default: updates overhead)
# Wheels for a GPU machine without network (once per checkout): bash experiments/gpu/wheels.sh
set -u
OUT=${OUT:-bench-out}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
parts=${*:-updates overhead}
# TIME_LIMIT (seconds from the start of this script) caps every part's timeout, so that the whole
# pass fits a fixed wall-clock limit whatever the parts before took; a part with no time left is skipped.
cap() { local left=$(( ${TIME_LIMIT:-100000} - SECONDS )); echo $(( $1 < left ? $1 : left )); }
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader > "$OUT/gpu.txt" 2>&1 || echo cpu > "$OUT/gpu.txt"
for part in $parts; do
  if [ "$(cap 1)" -le 0 ]; then echo "skipped $part: TIME_LIMIT reached"; continue; fi
  echo "== $part (${SECONDS}s)"
  case $part in
    updates)
      timeout $(cap 300) python3 -m experiments.bench_updates --batch 25 256 1024 --candidates 11 101 1001 \
        --population 1 --updates 50 --repeats 3 --out "$OUT/updates_pop1.json" > "$OUT/updates_pop1.log" 2>&1
      timeout $(cap 120) python3 -m experiments.bench_updates --batch 256 --candidates 101 --population 1 \
        --precision highest --updates 50 --repeats 3 --out "$OUT/updates_highest.json" > "$OUT/updates_highest.log" 2>&1
      timeout $(cap 200) python3 -m experiments.bench_updates --batch 256 --candidates 11 101 --population 64 \
        --updates 20 --repeats 2 --out "$OUT/updates_pop64.json" > "$OUT/updates_pop64.log" 2>&1
      tail -n 6 "$OUT"/updates_*.log ;;
    scoring)
      timeout $(cap ${SCORING_TIMEOUT:-200}) python3 -m experiments.bench_updates --batch 256 1024 --candidates 101 \
        --score-dtype float32 bfloat16 --population 1 --updates 50 --repeats 3 --out "$OUT/updates_scoring.json" \
        > "$OUT/updates_scoring.log" 2>&1
      tail -n 9 "$OUT/updates_scoring.log" ;;
    split)
      timeout $(cap ${SPLIT_TIMEOUT:-150}) python3 -m experiments.bench_scoring --dtype float32 bfloat16 \
        --out "$OUT/scoring_split.json" > "$OUT/scoring_split.log" 2>&1
      tail -n 12 "$OUT/scoring_split.log" ;;
    locomotion)
      # LOCO_OUT (default $OUT/locomotion): a folder in the checkout, e.g. results/loco8 (ignored
      # by git, so it stays on the machine between calls), lets LOCO_CHECKPOINT=1 save each
      # run's whole state after every chunk and a next call's LOCO_RESUME=1 go on from it; what
      # it holds but the states is copied to $OUT/locomotion after the run.
      loco_out=${LOCO_OUT:-$OUT/locomotion}
      timeout $(cap ${LOCO_TIMEOUT:-560}) python3 -m experiments.locomotion --out "$loco_out" --tasks ${LOCO_TASKS:-hopper} \
        --algos ${LOCO_ALGOS:-zospi td3} --seeds ${LOCO_SEEDS:-5} \
        --steps ${LOCO_STEPS:-300000} --num-envs ${LOCO_NUM_ENVS:-0} ${LOCO_REWARD_TERMS:+--reward-terms} \
        ${LOCO_CHECKPOINT:+--checkpoint} ${LOCO_RESUME:+--resume} ${LOCO_MAX_CHUNKS:+--max-chunks $LOCO_MAX_CHUNKS} \
        > "$OUT/locomotion.log" 2>&1
      if [ "$loco_out" != "$OUT/locomotion" ]; then
        mkdir -p "$OUT/locomotion" && tar -C "$loco_out" --exclude='*-state' -cf - . | tar -C "$OUT/locomotion" -xf -
      fi
      tail -n 12 "$OUT/locomotion.log" ;;
    overhead)
      timeout $(cap ${OVERHEAD_TIMEOUT:-300}) python3 -m experiments.bench --envs ${OVERHEAD_ENVS:-hopper halfcheetah} \
        --num-envs ${OVERHEAD_NUM_ENVS:-1024 4096} --iterations ${OVERHEAD_ITERATIONS:-50} --skip e2e profile ${OVERHEAD_SKIP:-} \
        ${OVERHEAD_PARTS:+--overhead-parts} --out "$OUT/overhead.json" > "$OUT/overhead.log" 2>&1
      tail -n 24 "$OUT/overhead.log" ;;
    profile)
      timeout $(cap ${PROFILE_TIMEOUT:-300}) python3 -m experiments.bench --envs ${PROFILE_ENVS:-hopper} --iterations 20 \
        --profile-envs ${PROFILE_NUM_ENVS:-8} --profile-updates ${PROFILE_NUM_ENVS:-8} ${PROFILE_ALGOS:+--profile-algos $PROFILE_ALGOS} \
        --skip overhead compile e2e --out "$OUT/profile.json" > "$OUT/profile.log" 2>&1
      tail -n 3 "$OUT/profile.log" ;;
    e2e)
      timeout $(cap 560) python3 -m experiments.bench --skip overhead compile profile --e2e-steps ${E2E_STEPS:-20000} \
        --e2e-population ${E2E_POPULATION:-1 64} --e2e-methods ${E2E_METHODS:-zospi rejax} --out "$OUT/e2e.json" > "$OUT/e2e.log" 2>&1
      tail -n 6 "$OUT/e2e.log" ;;
    maze)
      timeout $(cap ${MAZE_TIMEOUT:-560}) python3 -m experiments.maze_experiment --out "$OUT/maze" --no-figures \
        --compilation-cache /tmp/jaxcache --methods ${MAZE_METHODS:-zospi_ucb zospi td3 ddpg} > "$OUT/maze.log" 2>&1
      tail -n 12 "$OUT/maze.log" ;;
    population)
      timeout $(cap ${POPULATION_TIMEOUT:-200}) python3 -m experiments.bench_population --out "$OUT/population.json" \
        > "$OUT/population.log" 2>&1
      tail -n 8 "$OUT/population.log" ;;
  esac
done
cat "$OUT/gpu.txt"
