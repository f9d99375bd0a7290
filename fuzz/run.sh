#!/usr/bin/env bash
# fuzz/run.sh [SECONDS] [TARGET …]: runs each fuzz target for SECONDS (default 20) from its
# corpus in fuzz/corpus (and, for `world`, the DynaBARN worlds when they are found). New inputs
# go to a temporary directory, so the kept corpora change only when you copy finds in; a crash,
# a hang (> 10 s on one input) or an input using more than 2 GiB stops the run with the input
# saved under fuzz/artifacts/TARGET/. Needs cargo-fuzz (`cargo install cargo-fuzz`) and a
# nightly toolchain, or the stable one with RUSTC_BOOTSTRAP=1, which this script sets when no
# nightly is installed.
set -euo pipefail
cd "$(dirname "$0")"
secs=${1:-20}
[ $# -gt 0 ] && shift
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(world keyframes barn recording samples ros_log config decoder_json obstacle_sets model_dir)
fuzz=(cargo fuzz)
if rustup toolchain list 2>/dev/null | grep -q '^nightly'; then
  fuzz=(cargo +nightly fuzz)
else
  export RUSTC_BOOTSTRAP=1
fi
shared=${DYNA_LFLH_SHARED:-$PWD/../../shared}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for t in "${targets[@]}"; do
  seeds=("corpus/$t")
  if [ "$t" = world ] && [ -d "$shared/dynabarn/DynaBARN_worlds_60" ]; then
    seeds+=("$shared/dynabarn/DynaBARN_worlds_60")
  fi
  mkdir -p "$work/$t" "artifacts/$t"
  echo "== fuzz $t for ${secs} s"
  rc=0
  "${fuzz[@]}" run "$t" "$work/$t" "${seeds[@]}" -- \
    -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    > "$work/$t.log" 2>&1 || rc=$?
  # libFuzzer's progress lines are left out; its findings and final figures are shown.
  grep -E "^(#[0-9]+ *(INITED|DONE)|stat::number_of_executed_units|stat::new_units_added|==[0-9]+==|SUMMARY|thread .* panicked|.*deadly signal|.*Test unit written)" "$work/$t.log" || true
  if [ "$rc" -ne 0 ]; then
    # The failing input's bytes (the Debug dump) are in the artifact; the rest is shown.
    grep -v -E "^\s*\[[0-9]" "$work/$t.log" | cut -c1-300 | tail -40 >&2
    echo "fuzz target $t failed; the input is in fuzz/artifacts/$t" >&2
    exit 1
  fi
done
