#!/usr/bin/env bash
# Fuzzes one target with AFL++ for a while, then prints what it did.
#
#   fuzz/run.sh TARGET SECONDS     # TARGET: tfrecord scenario predict-proto predict-json submission weights
#   fuzz/run.sh report             # a table of every target's totals so far
#
# Needs `cargo install cargo-afl` and the driver built once:
#   cargo afl build --release -p amp-fuzz --features afl --bin amp-fuzz --target-dir target/afl
# Findings, queue and stats go to target/afl-out/TARGET (a second run resumes from there).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${1:-}" = report ]; then
    echo "| target | executions | seconds | per second | corpus | edges covered | crashes | hangs |"
    echo "|---|---|---|---|---|---|---|---|"
    for stats in target/afl-out/*/default/fuzzer_stats; do
        awk -F' *: ' -v t="$(basename "$(dirname "$(dirname "$stats")")")" '
            { v[$1] = $2 }
            END { printf "| %s | %d | %d | %.0f | %d | %s | %d | %d |\n", t, v["execs_done"], v["run_time"],
                  v["execs_done"] / (v["run_time"] > 0 ? v["run_time"] : 1), v["corpus_count"], v["bitmap_cvg"],
                  v["saved_crashes"], v["saved_hangs"] }' "$stats"
    done
    exit 0
fi
target=${1:?usage: fuzz/run.sh TARGET SECONDS}
seconds=${2:?usage: fuzz/run.sh TARGET SECONDS}
out=target/afl-out/$target
mkdir -p target/afl-out
input=fuzz/corpus/$target
# A run that already has a queue resumes it (AFL++ reads "-" as "resume").
[ -f "$out/default/fuzzer_stats" ] && input=-
# Loading a network takes far longer than decoding a message.
timeout_ms=2000
[ "$target" = weights ] && timeout_ms=20000
# Crashes are found by the exit status, not by core files; a 4 GB address-space cap makes an
# input that asks for gigabytes a finding rather than a stall.
AFL_SKIP_CPUFREQ=1 AFL_NO_UI=1 AFL_I_DONT_CARE_ABOUT_MISSING_CRASHES=1 AFL_AUTORESUME=1 \
    cargo afl fuzz -V "$seconds" -m 4096 -t "$timeout_ms" -i "$input" -o "$out" \
    -- target/afl/release/amp-fuzz "$target" > "$out.log" 2>&1 || { tail -30 "$out.log"; exit 1; }
stats=$out/default/fuzzer_stats
printf '%s: ' "$target"
awk -F' *: ' '$1 ~ /^(execs_done|run_time|execs_per_sec|saved_crashes|saved_hangs|corpus_count|bitmap_cvg)$/ { printf "%s=%s ", $1, $2 } END { print "" }' "$stats"
