#!/usr/bin/env bash
# Runs every fuzz target (fuzz/fuzz_targets) for SECONDS each (default 10),
# PARALLEL at a time (default 1), from its seeds (fuzz/seeds/NAME), the
# inputs that once crashed it (fuzz/regressions/NAME) and its growing corpus
# (fuzz/corpus/NAME, ignored by git). SEED fixes libFuzzer's random seed
# (the test command's smoke run passes 1, so a fresh clone runs the same
# mutations each time); without it each run draws its own. Stable Rust: libFuzzer's
# coverage instrumentation without a sanitizer (`-s none`). A crash, a
# timeout or an out-of-memory input fails the run; its input is left in
# fuzz/artifacts/NAME. Prints one line per target: runs, seconds, coverage.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
seconds=${1:-10}
parallel=${2:-1}
seed=${3:-0}
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked --version 0.13.2
cargo fuzz build -s none -O
mkdir -p logs
run() {
    local t=$1
    mkdir -p "corpus/$t"
    local inputs=("corpus/$t" "seeds/$t")
    [ -d "regressions/$t" ] && inputs+=("regressions/$t")
    cargo fuzz run -s none -O "$t" "${inputs[@]}" -- \
        -max_total_time="$seconds" -rss_limit_mb=2048 -timeout=20 -print_final_stats=1 \
        -seed="$seed" >"logs/$t.log" 2>&1
}
failed=0
pids=()
names=()
for t in $(cargo fuzz list); do
    run "$t" &
    pids+=($!)
    names+=("$t")
    if [ ${#pids[@]} -ge "$parallel" ]; then
        wait "${pids[0]}" || { echo "FAILED: ${names[0]} (fuzz/logs/${names[0]}.log)"; failed=1; }
        pids=("${pids[@]:1}")
        names=("${names[@]:1}")
    fi
done
for i in "${!pids[@]}"; do
    wait "${pids[$i]}" || { echo "FAILED: ${names[$i]} (fuzz/logs/${names[$i]}.log)"; failed=1; }
done
for t in $(cargo fuzz list); do
    runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "logs/$t.log" | grep -o '[0-9]*$' || echo "?")
    cov=$(grep -o 'cov: [0-9]*' "logs/$t.log" | tail -1 | grep -o '[0-9]*' || echo "?")
    corpus=$(ls "corpus/$t" | wc -l)
    echo "$t: $runs executions in ${seconds} s, coverage $cov edges, corpus $corpus"
done
exit $failed
