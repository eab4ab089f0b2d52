#!/usr/bin/env bash
# The whole pipeline for one track, from scratch: teacher (PPO), encoder
# dataset, encoder (detection + BYOL), student (DAgger), then the race.
#
#   bash scripts/pipeline.sh [track] [student rounds]    (default: circle 6)
#
# Runs in `runs/pipeline-<track>/` (gitignored), which starts empty: every
# example there reads and writes `models/`, `data/` and `results/` relative
# to it, so nothing shipped is read or overwritten (the encoder dataset
# flies the baseline controller on the tracks that have no teacher in that
# directory). Prints and writes each stage's wall time to
# `runs/pipeline-<track>/timing.json`. Stop other jobs first: the timing
# is only meaningful on an otherwise idle machine.
set -euo pipefail
track="${1:-circle}"
rounds="${2:-6}"
case "$track" in
  # `--patience 20` stops 20 evaluations (1.6 M steps) after the last
  # improvement once the teacher flies 10/10. Circle uses the gate-distance
  # progress like the other tracks: with today's training terminations the
  # shipped circle teacher's settings (centre-line progress, trained with
  # older code) got stuck hovering before gate 1 (6 M steps) or gate 3
  # (15 M steps, 0/10 at 13 M).
  circle) teacher_flags=(--steps 15000000 --progress gate-distance --patience 20) ;;
  figure8) teacher_flags=(--steps 15000000 --progress gate-distance --patience 20) ;;
  splits) teacher_flags=(--steps 15000000 --progress gate-distance --after-gate-prob 0.3 --patience 20) ;;
  *) echo "unknown track '$track' (circle, figure8, splits)" >&2; exit 2 ;;
esac
student_flags=(--track "$track" --rounds "$rounds")
[ "$track" = splits ] && student_flags+=(--steps 450)

root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
cargo build --release --examples
rev="$(git rev-parse HEAD)"
dir="runs/pipeline-$track"
rm -rf "$dir"
mkdir -p "$dir"
cd "$dir"

stages=()
stage() {
  local name="$1"
  shift
  echo "== $name: $*"
  local t0=$SECONDS
  "$@"
  local dt=$((SECONDS - t0))
  echo "== $name: ${dt} s"
  stages+=("\"$name\": $dt")
}

t_start=$SECONDS
stage teacher cargo run --release --example train_teacher -- --track "$track" "${teacher_flags[@]}"
stage dataset cargo run --release --example encoder_dataset
stage encoder cargo run --release --example train_encoder
stage student cargo run --release --example train_student -- "${student_flags[@]}"
total=$((SECONDS - t_start))
stage race cargo run --release --example race -- --track "$track"
{
  echo "{"
  echo "  \"track\": \"$track\","
  echo "  \"student_rounds\": $rounds,"
  echo "  \"git_revision_at_start\": \"$rev\","
  for s in "${stages[@]}"; do echo "  $s,"; done
  echo "  \"total_to_student_s\": $total"
  echo "}"
} > timing.json
cat timing.json
