#!/usr/bin/env bash
# Park the unfinished runs of reproduce.sh in git, so that a campaign longer than a session
# goes on in the next one even when that session starts on a fresh machine.
#
#   bash docs/results/park.sh park [WORKTREE ...]  # commit every unfinished run's latest checkpoint
#   bash docs/results/park.sh unpark [DIR]         # restore them, each into a worktree at its commit
#   bash docs/results/park.sh list                 # what is parked: commit, run, checkpoint
#   bash docs/results/park.sh keep [WORKTREE ...]  # commit the weights the figures need (park does it too)
#
# A run is unfinished when its folder (runs/repro/...) has a checkpoint (checkpoints/latest)
# and no summary.json. `park` copies, per unfinished run, its run_info.json, train.log, Hydra
# folder, logs and latest checkpoint (state and replay buffer) to
# parked/<commit>/<run folder>, where <commit> is the one its run_info.json records (the
# commit of the worktree it runs from), and commits parked/ to this checkout. It replaces
# what was parked before, so a run that has finished since leaves parked/ (its results are
# committed by reproduce.sh). WORKTREEs default to every worktree of this repository.
# A GRU-ODE run's checkpoint is about 5 MB (weights, targets and Adam state of both
# encoders and heads): git's history grows by that much per parked run and park.
#
# `unpark` takes, for each parked commit, a worktree of this repository at that commit where
# one exists (the same machine as the park), else creates DIR/wt-<first 7 hex> (DIR: this
# checkout's parent folder by default), and copies the parked runs into it, except a run
# whose folder there already has a checkpoint at least as far on. It names the lock folders
# there that no live instance holds (a run with one is skipped until it is removed).
# Then start reproduce.sh from that worktree as before (RESULTS_REPO=<this checkout>): each
# run takes up from its checkpoint (resume=auto).
#
# `keep` commits, for each finished run whose figures are made from its trained agent (KEEP:
# the folders under runs/repro, by default comparison/Pendulum-P, whose contexts the latent
# figure probes), the weights of its final checkpoint (recipes/latent.py and evaluate.py read
# them; no optimiser state, no buffer: about 2 MB for GRU-ODE) into
# docs/results/<run>/checkpoint/state.pt beside the results reproduce.sh committed, so that
# `reproduce.sh figures` remakes those figures on a fresh clone. A run whose results are not
# committed yet, or whose weights already are, is left alone.
#
# Park while the trainings are paused (pkill -STOP -f recipes/train.py; pkill -CONT after):
# a checkpoint written during the copy is retried, but a paused run cannot move on meanwhile.
set -euo pipefail
cd "$(dirname "$0")/../.."
. docs/results/common.sh  # instance_alive, commit_retrying
REPO=$(pwd)
PARKED=parked

step_of() {  # $1: run folder; the number of the checkpoint its latest pointer names
  local name
  name=$(cat "$1/checkpoints/latest" 2>/dev/null || true)
  name=${name##*_}
  echo $((10#${name:-0}))
}

commit_of() {  # $1: run folder; the commit its run_info.json records
  python3 -c 'import json, sys; print(json.load(open(sys.argv[1]))["git"]["commit"])' "$1/run_info.json"
}

copy_run() {  # $1: run folder, $2: destination folder; the run's latest checkpoint and records
  local src=$1 dest=$2 latest try
  for try in 1 2 3; do
    rm -rf "$dest"
    mkdir -p "$dest/checkpoints"
    latest=$(cat "$src/checkpoints/latest")
    if cp -r "$src/checkpoints/$latest" "$dest/checkpoints/" &&
      [ "$(cat "$src/checkpoints/latest")" = "$latest" ]; then
      cp "$src/checkpoints/latest" "$dest/checkpoints/latest"
      cp -r "$src/run_info.json" "$src/.hydra" "$dest/"
      [ -d "$src/logs" ] && cp -r "$src/logs" "$dest/"
      [ -f "$src/train.log" ] && cp "$src/train.log" "$dest/"
      return 0
    fi
    echo "park: $src wrote a checkpoint during the copy; again ($try)" >&2
    sleep 2
  done
  echo "park: could not copy $src" >&2
  return 1
}

KEEP=${KEEP:-comparison/Pendulum-P}

keep() {  # $@: worktrees; commit the final weights of the finished runs under KEEP
  local wt run rel family dest pattern summary n=0 kept=()
  [ $# -gt 0 ] || set -- $(git worktree list --porcelain | sed -n 's/^worktree //p')
  for wt in "$@"; do
    for pattern in $KEEP; do
      [ -d "$wt/runs/repro/$pattern" ] || continue
      while IFS= read -r summary; do
        run=$(dirname "$summary")
        rel=${run#"$wt"/runs/repro/}
        family=${rel%%/*}
        dest="docs/results/$family/runs/${rel#*/}"
        [ -f "$dest/summary.json" ] || continue  # its results are not committed (yet)
        # kept already: committed (an export whose commit failed is made and committed again)
        git ls-files --error-unmatch "$dest/checkpoint/state.pt" > /dev/null 2>&1 && continue
        if ! "${PYTHON:-python}" -c 'import sys; from torchrl_gruode.training.restore import export_weights
export_weights(sys.argv[1], sys.argv[2])' "$run" "$dest/checkpoint"; then
          echo "keep: could not export the weights of $run (is the project's venv active?)" >&2
          continue
        fi
        echo "kept the weights of $rel in $dest/checkpoint"
        kept+=("$dest/checkpoint")
        n=$((n + 1))
      done < <(find "$wt/runs/repro/$pattern" -name summary.json | sort)
    done
  done
  [ "$n" -eq 0 ] || commit_retrying . "results: the final weights of $n runs (park.sh keep)" "${kept[@]}"
}

park() {  # $@: worktrees
  local staging wt run rel commit n=0
  [ $# -gt 0 ] || set -- $(git worktree list --porcelain | sed -n 's/^worktree //p')
  keep "$@" || echo "park: keeping the finished runs' weights failed; parking the unfinished runs goes on" >&2
  staging=$(mktemp -d)
  for wt in "$@"; do
    [ -d "$wt/runs/repro" ] || continue
    while IFS= read -r latest; do
      run=$(dirname "$(dirname "$latest")")
      [ -f "$run/summary.json" ] && continue
      [ -f "$run/run_info.json" ] || { echo "park: $run has no run_info.json; skipped" >&2; continue; }
      rel=${run#"$wt"/}
      commit=$(commit_of "$run")
      copy_run "$run" "$staging/$commit/$rel"
      echo "parked $commit $rel at $(step_of "$run") frames"
      n=$((n + 1))
    done < <(find "$wt/runs/repro" -path '*/checkpoints/latest' | sort)
  done
  if [ -d "$PARKED" ]; then git rm -rq --ignore-unmatch "$PARKED"; fi
  rm -rf "$PARKED"
  mkdir -p "$PARKED"
  cp -r "$staging"/. "$PARKED"/
  rm -rf "$staging"
  cat > "$PARKED/README.md" <<'EOF'
# Parked runs

The latest checkpoints of reproduce.sh's unfinished runs, by the commit they run from, written
by `bash docs/results/park.sh park` at a session's end and restored by
`bash docs/results/park.sh unpark` at the next one's start. Not results: a run's results are
committed under docs/results when it finishes, and it leaves this folder at the next park.
EOF
  commit_retrying . "park: $n unfinished runs of reproduce.sh" "$PARKED"
}

unpark() {  # $1: the folder the worktrees go in
  local dir=${1:-$(dirname "$REPO")} commit wt run rel
  [ -d "$PARKED" ] || { echo "unpark: nothing is parked"; return 0; }
  for commit in "$PARKED"/*/; do
    commit=$(basename "$commit")
    wt=$(worktree_at "$commit")
    if [ -n "$wt" ]; then
      echo "worktree $wt at $commit (already there)"
    else
      wt="$dir/wt-${commit:0:7}"
      if [ ! -e "$wt" ]; then
        git worktree add -q --detach "$wt" "$commit"
        echo "worktree $wt at $commit"
      fi
    fi
    [ "$(git -C "$wt" rev-parse HEAD)" = "$commit" ] || { echo "unpark: $wt is not at $commit" >&2; return 1; }
    while IFS= read -r latest; do
      run=$(dirname "$(dirname "$latest")")
      rel=${run#"$PARKED/$commit"/}
      if [ -f "$wt/$rel/checkpoints/latest" ] && [ "$(step_of "$wt/$rel")" -ge "$(step_of "$run")" ]; then
        echo "kept $wt/$rel (its checkpoint is at $(step_of "$wt/$rel") frames)"
        continue
      fi
      rm -rf "${wt:?}/$rel"
      mkdir -p "$(dirname "$wt/$rel")"
      cp -r "$run" "$wt/$rel"
      echo "unparked $wt/$rel at $(step_of "$run") frames"
    done < <(find "$PARKED/$commit" -path '*/checkpoints/latest' | sort)
    stale_locks "$wt"
  done
}

worktree_at() {  # $1: commit; a worktree of this repository (not this checkout) at it, if any
  git worktree list --porcelain | awk -v c="$1" -v self="$REPO" '
    /^worktree / { wt = substr($0, 10) }
    /^HEAD / && $2 == c && wt != self { print wt; exit }'
}

stale_locks() {  # $1: worktree; name the locks there that no live instance holds
  # reproduce.sh skips a run whose lock folder exists; since the PID rule it takes over a
  # lock whose instance is gone, but a worktree at an older commit runs the older script,
  # which skips every lock, and a lock without a PID is never taken over
  local lock pid
  for lock in "$1"/runs/repro/locks/*/; do
    [ -d "$lock" ] || continue
    pid=$(cat "$lock/pid" 2>/dev/null || true)
    if [ -z "$pid" ] || ! instance_alive "$pid"; then
      echo "unpark: lock ${lock%/} has no live instance (PID ${pid:-none}); its run is skipped until it is removed: rm -r ${lock%/}" >&2
    fi
  done
}

list() {
  [ -d "$PARKED" ] || { echo "nothing is parked"; return 0; }
  find "$PARKED" -path '*/checkpoints/latest' | sort | while IFS= read -r latest; do
    run=$(dirname "$(dirname "$latest")")
    rel=${run#"$PARKED"/}
    echo "${rel%%/*} ${rel#*/} $(step_of "$run")"
  done
}

case ${1:-} in
  park) shift; park "$@" ;;
  unpark) shift; unpark "$@" ;;
  list) list ;;
  keep) shift; keep "$@" ;;
  *) echo "usage: $0 park [WORKTREE ...] | unpark [DIR] | list | keep [WORKTREE ...]" >&2; exit 2 ;;
esac
