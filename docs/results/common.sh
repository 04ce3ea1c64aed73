# Shell helpers of reproduce.sh and park.sh (sourced by both from the repository root).

instance_alive() {  # $1: PID; whether an instance of reproduce.sh runs as it (not a reused PID)
  kill -0 "$1" 2>/dev/null || return 1
  [ -r "/proc/$1/cmdline" ] || return 0  # no /proc: a live PID is taken as the instance
  tr '\0' ' ' < "/proc/$1/cmdline" | grep -q reproduce.sh
}

commit_retrying() {  # $1: repository, $2: message, $3...: paths in it; add and commit those paths
  # retried while another git process (the other script, or another instance) holds the
  # index; unchanged paths commit nothing and succeed
  local repo=$1 message=$2 try
  local path=("${@:3}")
  for try in 1 2 3 4 5; do
    if git -C "$repo" add -- "${path[@]}"; then
      if git -C "$repo" diff --cached --quiet -- "${path[@]}"; then echo "nothing changed in ${path[*]}"; return 0; fi
      git -C "$repo" commit -q -m "$message" -- "${path[@]}" && return 0
    fi
    echo "git is busy; again ($try)" >&2
    sleep 5
  done
  echo "could not commit ${path[*]}" >&2
  return 1
}
