#!/usr/bin/env bash
# Runs every benchmark (release, one thread each) and prints one table of their figures.
# Each benchmark prints lines `BENCH<TAB>name<TAB>value<TAB>unit<TAB>note`.
set -euo pipefail
out=${BENCH_OUT:-out/bench}
mkdir -p "$out"
raw="$out/raw.txt"
cargo bench --workspace 2>"$out/stderr.txt" | tee "$out/stdout.txt" | grep -a $'^BENCH\t' >"$raw" || true
if [[ ! -s $raw ]]; then
  echo "no benchmark printed a figure; see $out/stderr.txt" >&2
  exit 1
fi
{
  echo "| benchmark | value | unit | note |"
  echo "|---|---:|---|---|"
  awk -F'\t' '{ printf "| %s | %s | %s | %s |\n", $2, $3, $4, $5 }' "$raw"
} | tee "$out/table.md"
