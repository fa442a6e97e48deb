#!/usr/bin/env bash
# The GPU benchmark pass behind docs/performance.md, one call on one card. Writes logs and
# JSON under $OUT (default ./bench-out). Usage: bash experiments/gpu/bench_all.sh [part ...]
# parts: updates scoring split overhead profile e2e maze locomotion peers width fig3 population (default: updates overhead)
# A part that trains into a folder writes it to $OUT as one archive (<part>.tgz, training states left out).
# Wheels for the GPU machine (once per checkout): bash experiments/gpu/wheels.sh
set -u
OUT=${OUT:-bench-out}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
parts=${*:-updates overhead}
# TIME_LIMIT (seconds from the start of this script) caps every part's timeout, so that the whole
# pass fits a fixed wall-clock limit whatever the parts before took; a part with no time left is skipped.
cap() { local left=$(( ${TIME_LIMIT:-100000} - SECONDS )); echo $(( $1 < left ? $1 : left )); }
# pack DIR NAME: DIR (less its *-state checkpoints) as $OUT/NAME.tgz, so that $OUT stays a few flat files.
pack() { [ -d "$1" ] && tar -C "$1" --exclude='*-state' -czf "$OUT/$2.tgz" . ; }
# loco NAME ALGOS: experiments/locomotion.py with the LOCO_* settings into LOCO_OUT (default
# results/NAME: in the checkout and ignored by git, so it stays on a warm machine between calls and
# LOCO_RESUME=1 can go on from LOCO_CHECKPOINT=1's states), logged to $OUT/NAME.log, packed to $OUT/NAME.tgz.
loco() {
  local out=${LOCO_OUT:-results/$1}
  timeout $(cap ${LOCO_TIMEOUT:-560}) python3 -m experiments.locomotion --out "$out" --tasks ${LOCO_TASKS:-hopper} \
    --algos $2 --seeds ${LOCO_SEEDS:-5} \
    --steps ${LOCO_STEPS:-300000} --num-envs ${LOCO_NUM_ENVS:-0} ${LOCO_REWARD_TERMS:+--reward-terms} \
    ${LOCO_CHECKPOINT:+--checkpoint} ${LOCO_RESUME:+--resume} ${LOCO_MAX_CHUNKS:+--max-chunks $LOCO_MAX_CHUNKS} \
    > "$OUT/$1.log" 2>&1
  pack "$out" "$1"
  tail -n 12 "$OUT/$1.log"
}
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
      loco locomotion "${LOCO_ALGOS:-zospi td3}" ;;
    peers)
      # rejax's TD3 and brax's SAC (experiments/peers.py); brax's SAC compiles once per seed, and the
      # persistent cache lets the later seeds of a call reuse the first one's programs.
      JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-/tmp/jaxcache} loco peers "${LOCO_ALGOS:-td3-rejax}" ;;
    width)
      # ZOSPI and TD3 on hopper at WIDTH_ENVS envs per agent (experiments/width_study.py), into
      # results/width/envs-<W>/; WIDTH_RESUME=1 goes on from WIDTH_CHECKPOINT=1's states.
      timeout $(cap ${WIDTH_TIMEOUT:-560}) python3 -m experiments.width_study --out results/width \
        --widths ${WIDTH_ENVS:-40} --algos ${WIDTH_ALGOS:-zospi td3} --seeds ${WIDTH_SEEDS:-5} \
        ${WIDTH_CHECKPOINT:+--checkpoint} ${WIDTH_RESUME:+--resume} > "$OUT/width.log" 2>&1
      pack results/width width
      tail -n 14 "$OUT/width.log" ;;
    fig3)
      # Figure 3's Walker2d ablation (4 compiled groups, 30 members); a call cut short keeps the
      # finished members (members/<id>.csv) and the same line again trains the rest.
      timeout $(cap ${FIG3_TIMEOUT:-560}) python3 -m zospi_jax.run.sweep experiments/sweeps/fig3_local_range_walker2d.yaml \
        --out results/fig3_walker2d > "$OUT/fig3.log" 2>&1
      pack results/fig3_walker2d fig3
      tail -n 8 "$OUT/fig3.log" ;;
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
