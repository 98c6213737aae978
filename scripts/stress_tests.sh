#!/usr/bin/env bash
# The tests that involve signals, killed or awaited subprocesses, worker pools, Dask clusters, a browser or
# timeouts, run N times in a row (default 20) while two busy loops take the CPUs.
#
#   nice -n 10 scripts/stress_tests.sh [N]        # PYTHON=... to choose the interpreter (default .venv/bin/python)
#   STRESS_TESTS="tests/test_signals.py ..." scripts/stress_tests.sh 20   # only these (pytest node ids)
#
# Every run has its own pytest base temp; after it, no fieldkit temporary (".fieldkit-tmp-", ".fieldkit-write-")
# may be left there. Prints one line per run and, at the end, the failures per test. Exit status 0 when all
# N runs of every test passed and nothing was left behind, 1 otherwise (2: bad usage). The busy loops are
# started here and killed on exit, however the script ends.
set -uo pipefail
cd "$(dirname "$0")/.."

N="${1:-20}"
if ! [[ "$N" =~ ^[1-9][0-9]*$ ]]; then
  echo "usage: scripts/stress_tests.sh [N >= 1]" >&2
  exit 2
fi
PYTHON="${PYTHON:-.venv/bin/python}"
[ -x "$PYTHON" ] || PYTHON="$(command -v python3)"

# What runs: whole files whose every test starts processes, sends signals or waits; single tests elsewhere.
# (tests/test_signals.py includes Ctrl-C of fieldkit demo while its helper process works.)
SELECTION=(
  tests/test_signals.py                 # SIGINT/SIGTERM/SIGKILL of real import, simulate, replay, sweep
  tests/test_executor.py                # process pool, Dask LocalCluster, unreachable scheduler
  tests/test_beside.py                  # work on a helper process while this one goes on; closing a busy pool
  tests/test_ci_run.py                  # .ci/run in bash with stand-in tools
  tests/test_report_browser.py          # headless Chromium over a pipe (waits for the load event)
  tests/test_viewer_browser.py          # the .rrd in the Rerun web viewer (rerun --serve-web + headless Chromium)
  tests/test_fuzz.py::test_fuzz_budget  # fuzz worker processes with a per-case timeout
  tests/test_sweep.py::test_local_pool_and_dask_cluster_give_identical_results
  tests/test_sweep.py::test_killed_worker_loses_no_finished_result_and_the_rerun_completes
  tests/test_sweep.py::test_dask_reruns_the_work_of_a_killed_worker_within_the_same_sweep
  tests/test_sweep.py::test_bad_input_is_one_line_and_exit_2
  "tests/test_cli_errors.py::test_cli_error_table[sweep-scheduler]"
  "tests/test_cli_errors.py::test_cli_error_table[sweep-scheduler-bad]"
  tests/test_cli_errors.py::test_subprocess_errors_are_one_line
  tests/test_nmpc.py::test_compiled_cache_second_construction_is_fast
  tests/test_scheduler_peers.py         # fake schedulers, a real one, Ctrl-C during a pool sweep
  tests/test_catalog.py::test_sigint_mid_add_leaves_a_readable_catalog_and_a_rerun_completes_it
  tests/test_catalog.py::test_process_pool_and_a_loopback_dask_cluster_give_identical_rows
)

if [ -n "${STRESS_TESTS:-}" ]; then
  read -r -a SELECTION <<<"$STRESS_TESTS"
fi

WORK="$(mktemp -d "${TMPDIR:-/tmp}/fieldkit-stress.XXXXXX")"
LOOPS=()
cleanup() {
  local pid
  for pid in "${LOOPS[@]}"; do
    kill "$pid" 2>/dev/null
    wait "$pid" 2>/dev/null
  done
  if [ "${status:-1}" -eq 0 ]; then
    rm -rf "$WORK"
  else
    echo "stress: logs and JUnit files kept in $WORK"
  fi
}
status=1
trap cleanup EXIT
trap 'status=1; exit 1' INT TERM
for _ in 1 2; do
  ( while :; do :; done ) &
  LOOPS+=("$!")
done
status=0
echo "stress: $N run(s) of ${#SELECTION[@]} selections under 2 busy loops (pids ${LOOPS[*]}), $(nproc) CPU(s)"

for ((i = 1; i <= N; i++)); do
  base="$WORK/run-$i"
  start=$SECONDS
  "$PYTHON" -m pytest -q -p no:cacheprovider --basetemp="$base" --junitxml="$WORK/junit-$i.xml" \
    "${SELECTION[@]}" >"$WORK/log-$i.txt" 2>&1
  rc=$?
  left="$(find "$base" \( -name '*.fieldkit-tmp-*' -o -name '*.fieldkit-write-*' \) -print 2>/dev/null)"
  summary="$(tail -n 1 "$WORK/log-$i.txt")"
  echo "run $i/$N: exit $rc in $((SECONDS - start)) s: $summary"
  if [ "$rc" -ne 0 ]; then
    status=1
    grep -E '^(FAILED|ERROR) ' "$WORK/log-$i.txt" | sed 's/^/    /'
  fi
  if [ -n "$left" ]; then
    status=1
    echo "    temporaries left behind:"
    echo "$left" | sed 's/^/      /'
  fi
  rm -rf "$base"
done

"$PYTHON" - "$WORK" "$N" <<'EOF'
import sys
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

work, n = Path(sys.argv[1]), int(sys.argv[2])
runs, failed, skipped = Counter(), Counter(), Counter()
for i in range(1, n + 1):
    path = work / f"junit-{i}.xml"
    if not path.exists():
        continue
    for case in ET.parse(path).getroot().iter("testcase"):
        name = f"{case.get('classname', '')}::{case.get('name', '')}"
        runs[name] += 1
        if case.find("failure") is not None or case.find("error") is not None:
            failed[name] += 1
        elif case.find("skipped") is not None:
            skipped[name] += 1
print(f"stress: {len(runs)} tests, {sum(runs.values())} test runs, {sum(failed.values())} failed, "
      f"{sum(skipped.values())} skipped")
for name in sorted(runs):
    if failed[name]:
        print(f"  FAILED {failed[name]} of {runs[name]}: {name}")
for name in sorted(skipped):
    print(f"  skipped {skipped[name]} of {runs[name]}: {name}")
short = [name for name, k in runs.items() if k < n]
for name in sorted(short):
    print(f"  ran only {runs[name]} of {n} times: {name}")
sys.exit(1 if failed or short else 0)
EOF
[ $? -eq 0 ] || status=1
if [ "$status" -eq 0 ]; then
  echo "stress: all $N runs passed, no temporary left behind"
else
  echo "stress: FAILED (see above)"
fi
exit "$status"
