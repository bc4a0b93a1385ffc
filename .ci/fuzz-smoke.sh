#!/usr/bin/env bash
# Every cargo-fuzz target of fuzz/ briefly on its corpus: the libFuzzer binaries built with the
# nightly toolchain and the instrumentation cargo-fuzz uses (coverage counters, comparison
# tracing, `cfg(fuzzing)`, debug assertions), without installing cargo-fuzz. A crash, a leak of
# memory past the limit or a hang fails CI; the inputs that did are kept under target/fuzz-artifacts/.
# Usage: .ci/fuzz-smoke.sh [SECONDS_PER_TARGET]   (default 15)
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-15}
triple=$(rustc -vV | sed -n 's/^host: //p')
flags="-Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4"
flags+=" -Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table"
flags+=" -Cllvm-args=-sanitizer-coverage-trace-compares --cfg fuzzing -Cdebug-assertions -Coverflow-checks"
# --target keeps the instrumentation off build scripts and proc macros, as cargo-fuzz does.
RUSTFLAGS="$flags" cargo +nightly build --locked --manifest-path fuzz/Cargo.toml --bins \
  --target "$triple" --target-dir target/fuzz
mkdir -p target/fuzz-artifacts
for src in fuzz/fuzz_targets/*.rs; do
  t=$(basename "$src" .rs)
  work=$(mktemp -d)
  echo "fuzz $t: ${secs} s on fuzz/corpus/$t"
  "target/fuzz/$triple/debug/$t" "$work" "fuzz/corpus/$t" -max_total_time="$secs" \
    -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
    -artifact_prefix="target/fuzz-artifacts/$t-" 2>"target/fuzz-artifacts/$t.log" \
    || { tail -n 40 "target/fuzz-artifacts/$t.log"; echo "error: fuzz target $t failed (input in target/fuzz-artifacts/)" >&2; exit 1; }
  grep -E '^stat::number_of_executed_units|^Done' "target/fuzz-artifacts/$t.log" || true
  rm -rf "$work"
done
