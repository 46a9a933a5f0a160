#!/usr/bin/env bash
# Run every benchmark once and write their reports to docs/benchmarks-latest.txt.
# Usage (from the repository root, with the project installed): bash benchmarks/run_all.sh [PYTHON]
# Every script cleans its own temporary files; each measures its reference in the same run.
set -euo pipefail
cd "$(dirname "$0")/.."
py="${1:-python}"
out=docs/benchmarks-latest.txt
tmp="$out.part$$"
{
  echo "# rins-cal benchmarks, $(date -u '+%Y-%m-%d %H:%M UTC'), $(nproc) cores, git $(git rev-parse --short HEAD 2>/dev/null || echo '?')"
  echo "# each script measures its reference in the same run; regenerate: bash benchmarks/run_all.sh"
  echo "# load average at the start: $(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo '?') (a shared machine: compare ratios)"
  for b in bench_strapdown bench_simulate bench_linear bench_budget bench_scaling bench_fit bench_align bench_moving bench_allan; do
    echo
    echo "=== benchmarks/$b.py"
    rc=0
    PYTHONPATH=. "$py" "benchmarks/$b.py" 2>&1 || rc=$?
    [ "$rc" -eq 0 ] || echo "(benchmarks/$b.py exit status $rc: a target missed, or a failure above)"
  done
  echo
  echo "# load average at the end: $(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo '?')"
} > "$tmp"
mv "$tmp" "$out"
echo "wrote $out"
