#!/usr/bin/env bash
# Run every benchmark once and write their reports to docs/benchmarks-latest.txt.
# Usage (from the repository root, with the project installed): bash benchmarks/run_all.sh [PYTHON]
# Each script measures its reference in the same run and removes its temporary files; this
# script also runs them with TMPDIR set to one folder of its own, reports anything left
# there, and removes it. RUN_ALL_SKIP="bench_design bench_scaling" leaves benchmarks out (the
# report says so). About 6.5 minutes on the session-11 2-core machine (measured at 7e7d54b), 3 of them the
# design benchmark (27 minutes at 58f55ef on the older, shared machine); each script's time is printed
# after its report.
set -euo pipefail
cd "$(dirname "$0")/.."
# as an installed package runs: bytecode cached (a sandbox that sets this recompiles every module
# in every fresh process, 0.3-0.8 s a command)
unset PYTHONDONTWRITEBYTECODE
py="${1:-$( [ -x .venv/bin/python ] && echo .venv/bin/python || echo python)}"   # the README's venv when there is one
out=docs/benchmarks-latest.txt
tmp="$out.part$$"
scratch="$(mktemp -d "${TMPDIR:-/tmp}/rins-cal-bench.XXXXXX")"
trap 'rm -rf "$scratch" "$tmp"' EXIT
benches="bench_startup bench_strapdown bench_simulate bench_kinematics bench_linear bench_budget bench_scaling bench_fit
 bench_navigate_read bench_moving bench_align bench_allan bench_import bench_design"
start=$(date +%s)
{
  echo "# rins-cal benchmarks, $(date -u '+%Y-%m-%d %H:%M UTC'), $(nproc) cores, git $(git rev-parse --short HEAD 2>/dev/null || echo '?')"
  echo "# each script measures its reference in the same run; regenerate: bash benchmarks/run_all.sh"
  echo "# load average at the start: $(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo '?') (a shared machine: compare ratios)"
  for b in $benches; do
    echo
    echo "=== benchmarks/$b.py"
    if [[ " ${RUN_ALL_SKIP:-} " == *" $b "* ]]; then
      echo "(skipped: RUN_ALL_SKIP)"
      continue
    fi
    rc=0
    t0=$(date +%s)
    TMPDIR="$scratch" PYTHONPATH=. "$py" "benchmarks/$b.py" 2>&1 || rc=$?
    [ "$rc" -eq 0 ] || echo "(benchmarks/$b.py exit status $rc: a target missed, or a failure above)"
    echo "(benchmarks/$b.py took $(( $(date +%s) - t0 )) s; load average now $(cut -d' ' -f1 /proc/loadavg 2>/dev/null || echo '?'))"
    left=$(find "$scratch" -mindepth 1 -maxdepth 1 | wc -l)
    if [ "$left" -ne 0 ]; then
      echo "(benchmarks/$b.py left $left temporary entries behind: $(du -sh "$scratch" | cut -f1); removed)"
      find "$scratch" -mindepth 1 -maxdepth 1 -exec rm -rf {} +
    fi
  done
  echo
  echo "# load average at the end: $(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo '?'); all benchmarks took $(( $(date +%s) - start )) s"
} > "$tmp"
mv "$tmp" "$out"
echo "wrote $out"
