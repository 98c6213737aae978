#!/usr/bin/env bash
# Run a command and, while it runs, say every few seconds that it is still running, so that no step of
# `make` is silent for more than HEARTBEAT_S seconds (default 8). pip, for one, prints nothing while it
# unpacks and installs the ~1.7 GB of wheels it has collected (78 s measured on a loaded machine).
#
#   scripts/heartbeat.sh "installing the packages (pip)" python -m pip install ...
#
# Exit status: the command's. The heartbeat stops when the command ends, however it ends.
set -u
what="$1"
shift
every="${HEARTBEAT_S:-8}"
"$@" &
pid=$!
start=$SECONDS
trap 'kill "$pid" 2>/dev/null' INT TERM
while kill -0 "$pid" 2>/dev/null; do
  for _ in $(seq "$every"); do
    sleep 1
    kill -0 "$pid" 2>/dev/null || break 2
  done
  echo "== make: still ${what}: $((SECONDS - start)) s so far"
done
wait "$pid"
