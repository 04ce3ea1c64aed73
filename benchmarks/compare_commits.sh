#!/usr/bin/env bash
# Before/after speed of commits, in one run: update_speed and encoder_speed of each
# commit (a detached worktree in $TMPDIR), alternating commit by commit, REPEATS rounds,
# so drifts in machine load hit all alike. Prints every run's summary lines; compare
# medians across rounds.
#
#   bash benchmarks/compare_commits.sh <commit> [<commit> ...]
#   REPEATS=3 UPDATE_ARGS="--encoders gruode,gru,mlp --algos sac" bash benchmarks/compare_commits.sh 2674939 HEAD
#
# With one torch thread (the default here, OMP_NUM_THREADS=1) and run in its own
# scheduling group at top priority, the timings hold on a machine busy with trainings:
#   setsid bash -c 'echo -20 > /proc/self/autogroup; exec bash benchmarks/compare_commits.sh A B'
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 1 ] || { echo "usage: $0 <commit> [<commit> ...]" >&2; exit 2; }
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
REPEATS=${REPEATS:-3}
UPDATE_ARGS=${UPDATE_ARGS:-"--encoders gruode,gru,mlp --algos sac --repeats 15 --warmup 3"}
ENCODER_ARGS=${ENCODER_ARGS:-"--repeats 20"}
root=$(mktemp -d)
trap 'for c in "${trees[@]}"; do git worktree remove --force "$c" >/dev/null 2>&1 || true; done; rm -rf "$root"' EXIT
trees=()
for commit in "$@"; do
  tree="$root/$(git rev-parse --short "$commit")"
  git worktree add --detach "$tree" "$commit" >/dev/null 2>&1
  trees+=("$tree")
  (cd "$tree" && PYTHONPATH="$tree" python -c "import torchrl_gruode; print('$commit ->', torchrl_gruode.__file__)")
done
for round in $(seq 1 "$REPEATS"); do
  for tree in "${trees[@]}"; do
    name=$(basename "$tree")
    echo "=== round $round, commit $name: update_speed $UPDATE_ARGS"
    # shellcheck disable=SC2086
    (cd "$tree" && PYTHONPATH="$tree" python benchmarks/update_speed.py $UPDATE_ARGS 2>&1 | grep -v Warning | tail -12)
    echo "=== round $round, commit $name: encoder_speed $ENCODER_ARGS"
    # shellcheck disable=SC2086
    (cd "$tree" && PYTHONPATH="$tree" python benchmarks/encoder_speed.py $ENCODER_ARGS 2>&1 | grep -v Warning | tail -20)
  done
done
