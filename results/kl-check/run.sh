#!/usr/bin/env bash
# PPO with SB3's KL early stop (target_kl) against the same runs without it.
# Trains the cells below at the medium preset's budget and seed 1, with zoo_configs/ plus
# `target_kl: $TARGET_KL`, into results/kl-check/runs/; summarise.py compares every run with the
# same cell of results/medium/runs/ (trained without target_kl; training is deterministic at one
# thread, so those runs are what this command gives without the early stop).
# Usage: bash results/kl-check/run.sh   (2 runs at a time, one thread each; about 25 min)
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PY:-.venv/bin/python}
TARGET_KL=${TARGET_KL:-0.01}
STEPS=${STEPS:-338640}
OUT=results/kl-check
CONF=$(mktemp -d)
trap 'rm -rf "$CONF"' EXIT
cp zoo_configs/*.yml "$CONF"/
# Set target_kl in every section that sets clip_range (replacing any value already there).
sed -i -e '/^  target_kl:/d' -e "s/^  clip_range: \(.*\)$/  clip_range: \1\n  target_kl: $TARGET_KL/" "$CONF"/*.yml
run() {  # condition policy seed
  local dir=$OUT/runs/$1/$2/$3
  [ -f "$dir/config.yml" ] && grep -q '^interrupted: false' "$dir/config.yml" && return 0
  rm -rf "$dir"
  "$PY" -m sb3_penguin.experiments.train --env "$1" --policy "$2" --seed "$3" --steps "$STEPS" \
    --threads 1 --conf-dir "$CONF" --log-dir "$OUT/staging" --no-progress-bar > "$OUT/staging/$1-$2-$3.log" 2>&1
  mv "$OUT/staging/$1-$2-$3.log" "$OUT/staging/$1/$2/$3/train.log"  # SB3 prints its early stops
  rm -f "$OUT/staging/$1/$2/$3/model.zip"  # keep the repository small: only the logs are compared
  mkdir -p "$(dirname "$dir")"
  mv "$OUT/staging/$1/$2/$3" "$dir"
}
mkdir -p "$OUT/staging"
for env in SpreadBias-v0 SpreadSafety-v0; do
  for policy in penguin e2gn2; do run "$env" "$policy" 1 & done; wait
  for policy in blend gnn; do run "$env" "$policy" 1 & done; wait
done
rm -rf "$OUT/staging"
"$PY" "$OUT/summarise.py" > "$OUT/results.md"
# The first far update of two of the runs above without target_kl, replayed one optimizer step.
{ "$PY" "$OUT/probe.py" --env SpreadSafety-v0 --policy penguin --seed 1 --update 21
  echo
  "$PY" "$OUT/probe.py" --env SpreadBias-v0 --policy e2gn2 --seed 1 --update 43; } > "$OUT/probe.md"
cat "$OUT/results.md" "$OUT/probe.md"
