#!/usr/bin/env bash
# The whole pipeline for one track, from scratch: teacher (PPO), encoder
# dataset, encoder (detection + BYOL), student (DAgger), then the race.
#
#   bash scripts/pipeline.sh [track] [student rounds]    (default: circle 6)
#
# Every stage runs from the shipped recipe of its model
# (`configs/recipes/`), with the overrides below, and writes into
# `runs/pipeline-<track>/` (gitignored), which starts empty: the student is
# distilled from the teacher trained here and sees through the encoder
# trained here, and nothing shipped is read or overwritten (the encoder
# dataset flies the baseline controller on the tracks with no teacher
# here). Prints and writes each stage's wall time to
# `runs/pipeline-<track>/timing.json`. Stop other jobs first: the timing
# is only meaningful on an otherwise idle machine.
set -euo pipefail
track="${1:-circle}"
rounds="${2:-6}"
case "$track" in
  # `--patience 20` stops 20 evaluations (1.6 M steps) after the last
  # improvement once the teacher flies 10/10; every track uses the
  # gate-distance progress.
  circle|figure8|splits) teacher_flags=(--steps 15000000 --progress gate-distance --patience 20 --collision-margin 0) ;;
  *) echo "unknown track '$track' (circle, figure8, splits)" >&2; exit 2 ;;
esac

root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
cargo build --release --examples
rev="$(git rev-parse HEAD)"
dir="$root/runs/pipeline-$track"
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

ex() { "$root/target/release/examples/$1" "${@:2}"; }
t_start=$SECONDS
stage teacher ex train_teacher --recipe "teacher-$track" "${teacher_flags[@]}" --out "$dir/teacher.safetensors"
stage dataset ex encoder_dataset --recipe encoder --data "$dir/data" --flight-teachers "$track=$dir/teacher.safetensors"
stage encoder ex train_encoder --recipe encoder --data "$dir/data" --out "$dir/encoder.safetensors"
stage student ex train_student --recipe "student-$track" --rounds "$rounds" \
  --teacher "$dir/teacher.safetensors" --encoder "$dir/encoder.safetensors" --out "$dir/student.safetensors"
total=$((SECONDS - t_start))
stage race ex race --track "$track" --weights "$dir/student.safetensors"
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
