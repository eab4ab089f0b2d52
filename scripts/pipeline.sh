#!/usr/bin/env bash
# The whole pipeline for one track, from scratch, as the shipped default
# student was made: teacher (PPO), encoder dataset, encoder (detection +
# BYOL), the student ensemble (DAgger, three or six members), then the race.
#
#   bash scripts/pipeline.sh [track] [--grad-shards N] [--jobs N]
#     [--teacher-grad-shards N] [train_student flags…]
#
# (default track: circle), e.g. `bash scripts/pipeline.sh splits
# --grad-shards 2 --jobs 3 --teacher-grad-shards 2`: `--grad-shards N` computes every minibatch's
# gradients of the encoder (and, with `--jobs 1`, of the student members)
# in N slices side by side (equal to one slice's up to rounding, faster on
# two cores); `--jobs N` trains up to N student members side by side, each
# on one thread pool of its own and with one gradient slice, as its recipe
# says (the members equal those trained one after another; on two cores
# faster than one after another in two slices); `--teacher-grad-shards N`
# does the same for every PPO minibatch of the teachers (their recipes
# say one slice, which the shipped teachers were trained with: with N > 1
# the teachers are another run, 0.7-0.8 times the time; on Split-S one
# such run raced 1.131 x the minimum lap against the shipped 1.091 x,
# docs/teacher-speed.md). Every stage runs
# the recipe of the track's shipped model (`configs/recipes/`):
#
#   circle   teacher-circle-racing-line
#   figure8  teacher-figure8-racing-line
#   splits   teacher-splits-racing-line, then teacher-splits-racing-line-ft
#   all      encoder-96-s1 (dataset and training)
#   circle   student-circle-unseen-96-six-ensemble (two member recipes)
#   figure8  student-figure8-unseen-96-ensemble
#   splits   student-splits-unseen-96-pm50-ensemble
#
# with one change: the stages read only what was trained here, in
# `runs/pipeline-<track>/` (gitignored, emptied first). The student is
# distilled from the teacher trained here and sees through the encoder
# trained here; the encoder dataset's rollouts on this track follow that
# teacher, those on the other two tracks the baseline controller (the
# shipped encoder's dataset flew the older gate-distance teachers of circle
# and figure8). Nothing shipped is read or overwritten. Other flags go to
# `train_student` (every member). Prints and writes each stage's wall time
# to `runs/pipeline-<track>/timing.json`. Stop other jobs first: the timing
# is only meaningful on an otherwise idle machine.
set -euo pipefail
track="${1:-circle}"
shift || true
shard_flags=()
teacher_flags=()
jobs=1
student_flags=()
while (($#)); do
  if [[ "$1" == --grad-shards ]]; then
    (($# >= 2)) || { echo "--grad-shards needs a value" >&2; exit 2; }
    shard_flags=(--grad-shards "$2")
    shift 2
  elif [[ "$1" == --teacher-grad-shards ]]; then
    (($# >= 2)) || { echo "--teacher-grad-shards needs a value" >&2; exit 2; }
    teacher_flags=(--grad-shards "$2")
    shift 2
  elif [[ "$1" == --jobs ]]; then
    (($# >= 2)) || { echo "--jobs needs a value" >&2; exit 2; }
    jobs="$2"
    shift 2
  else
    student_flags+=("$1")
    shift
  fi
done
case "$track" in
  circle) teachers=(teacher-circle-racing-line); student=student-circle-unseen-96-six-ensemble ;;
  figure8) teachers=(teacher-figure8-racing-line); student=student-figure8-unseen-96-ensemble ;;
  splits) teachers=(teacher-splits-racing-line teacher-splits-racing-line-ft); student=student-splits-unseen-96-pm50-ensemble ;;
  *) echo "unknown track '$track' (circle, figure8, splits)" >&2; exit 2 ;;
esac

root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
cargo build --release --examples
rev="$(git rev-parse HEAD)"
bin="${CARGO_TARGET_DIR:-$root/target}/release/examples"
dir="$root/runs/pipeline-$track"
rm -rf "$dir"
mkdir -p "$dir"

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

ex() { "$bin/$1" "${@:2}"; }
t_start=$SECONDS
# A fine-tuning recipe starts from the teacher of the stage before.
init=()
for t in "${teachers[@]}"; do
  stage "$t" ex train_teacher --recipe "configs/recipes/$t.toml" "${init[@]}" \
    --out "$dir/$t.safetensors" "${teacher_flags[@]}"
  init=(--init "$dir/$t.safetensors")
done
teacher="$dir/${teachers[-1]}.safetensors"
stage dataset ex encoder_dataset --recipe configs/recipes/encoder-96-s1.toml --data "$dir/data" \
  --flight-teachers "$track=$teacher" --preview "$dir/encoder_dataset-preview.png"
stage encoder ex train_encoder --recipe configs/recipes/encoder-96-s1.toml --data "$dir/data" \
  --out "$dir/encoder.safetensors" "${shard_flags[@]}"
# Members side by side keep their recipe's one gradient slice.
member_flags=(--jobs "$jobs")
((jobs > 1)) || member_flags+=("${shard_flags[@]}")
stage student ex train_student --recipe "configs/recipes/$student.toml" \
  --teacher "$teacher" --encoder "$dir/encoder.safetensors" --out "$dir/student.toml" \
  "${member_flags[@]}" "${student_flags[@]}"
total=$((SECONDS - t_start))
stage race ex race --track "$track" --weights "$dir/student.toml"
{
  echo "{"
  echo "  \"track\": \"$track\","
  echo "  \"student_recipe\": \"$student\","
  printf '  "grad_shards_flags": "%s",\n' "${shard_flags[*]}"
  printf '  "teacher_flags": "%s",\n' "${teacher_flags[*]}"
  printf '  "member_flags": "%s",\n' "${member_flags[*]}"
  printf '  "student_flags": "%s",\n' "${student_flags[*]}"
  echo "  \"git_revision_at_start\": \"$rev\","
  for s in "${stages[@]}"; do echo "  $s,"; done
  echo "  \"total_to_student_s\": $total"
  echo "}"
} > "$dir/timing.json"
cat "$dir/timing.json"
