#!/usr/bin/env bash
# PPO agent-steps/s of PenguinPolicy on Spread-v0 (one thread) with the native kernel before and
# after it took the machine's vector width, and on the PyTorch path; writes
# bench/vector-width-check.txt. Run from the repository root: bash bench/vector_width_check.sh
set -euo pipefail
OLD=8cc1972  # the last commit with 64-byte vectors everywhere
out=bench/vector-width-check.txt
tmp=$(mktemp -d)
git worktree add -q --detach "$tmp/old" "$OLD"
trap 'git worktree remove --force "$tmp/old"; rm -rf "$tmp"' EXIT
PY=${PY:-$PWD/.venv/bin/python}
# train DIR: the code of the checkout DIR (python -m puts the working directory first on the path)
train() { (cd "$1" && OMP_NUM_THREADS=1 "$PY" -m sb3_penguin.experiments.train --env Spread-v0 --policy penguin \
  --steps 7968 --threads 1 --log-dir "$tmp/logs" --no-progress-bar 2>&1 | grep -E "^\|    fps" | tail -1); }
{
  echo "# $(date -u '+%Y-%m-%d %H:%M') UTC, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)," \
    "AVX-512: $(grep -q avx512f /proc/cpuinfo && echo yes || echo no); last PPO update's time/fps"
  train "$tmp/old" >/dev/null  # builds the old kernel first
  echo "native kernel, 64-byte vectors ($OLD): $(train "$tmp/old")"
  echo "native kernel, the machine's width ($(git rev-parse --short HEAD)): $(train .)"
  echo "PyTorch path (SB3_PENGUIN_NATIVE=0): $(SB3_PENGUIN_NATIVE=0 train .)"
} > "$out"
cat "$out"
