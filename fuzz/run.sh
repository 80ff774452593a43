#!/usr/bin/env bash
# Run every libFuzzer target of fuzz/ for a bounded time; exit non-zero when one finds a
# crash (a panic, a failed invariant, a timeout or out-of-memory).
#
#   fuzz/run.sh [SECONDS_PER_TARGET]        (default 60)
#
# Environment:
#   FUZZ_TARGETS="run_request measurement"  only these targets (default: `cargo fuzz list`)
#   FUZZ_MERGE=1      afterwards rewrite the committed corpus fuzz/corpus/<target> as its seeds
#                     plus a small set of inputs, old or new, that covers every feature
#                     reached (libFuzzer -set_cover_merge, then fuzz/minimize.py)
#   FUZZ_MAX_LEN      largest input in bytes (default 32768)
#   FUZZ_TIMEOUT      seconds one input may take before it counts as a hang (default 10)
#   FUZZ_SANITIZER    address (default) or none (more executions per second)
#   CARGO_TARGET_DIR  where the instrumented build goes (default fuzz/target)
#   FUZZ_SKIP_CHECKS=m-definite   read by the targets: switch off a check whose bug is known
#                     and reported (fuzz/regressions/README.md), to fuzz on past it
#
# Without FUZZ_MERGE the committed corpus is only read: new inputs go to
# fuzz/target/corpus/<target> (kept between runs), crashes to fuzz/artifacts/<target>/
# (reproduce with `cargo fuzz run <target> <file>`).
set -euo pipefail
cd "$(dirname "$0")/.."

secs="${1:-60}"
case "$secs" in
'' | *[!0-9]*)
    echo "usage: fuzz/run.sh [SECONDS_PER_TARGET]" >&2
    exit 2
    ;;
esac
max_len="${FUZZ_MAX_LEN:-32768}"
timeout_s="${FUZZ_TIMEOUT:-10}"
sanitizer="${FUZZ_SANITIZER:-address}"

if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "== installing cargo-fuzz"
    cargo install cargo-fuzz --locked
fi

# cargo-fuzz passes -Z flags to rustc (sanitizer, coverage passes): a nightly toolchain
# when there is one, else the stable one with RUSTC_BOOTSTRAP=1.
toolchain=()
if command -v rustup >/dev/null 2>&1 && rustup toolchain list | grep -q '^nightly'; then
    toolchain=(+nightly)
else
    export RUSTC_BOOTSTRAP=1
fi
# CARGO_TARGET_DIR, when set, is where the instrumented build goes (default fuzz/target).
fuzz() {
    local sub=$1
    shift
    cargo "${toolchain[@]}" fuzz "$sub" ${CARGO_TARGET_DIR:+--target-dir "$CARGO_TARGET_DIR"} "$@"
}
echo "== $(cargo "${toolchain[@]}" --version)${RUSTC_BOOTSTRAP:+ with RUSTC_BOOTSTRAP=1}, $(cargo fuzz --version)"

if [ -n "${FUZZ_TARGETS:-}" ]; then
    read -r -a targets <<<"$FUZZ_TARGETS"
else
    mapfile -t targets < <(cargo "${toolchain[@]}" fuzz list)
fi

start=$(date +%s)
echo "== cargo fuzz build (sanitizer: $sanitizer)"
if [ -n "${FUZZ_TARGETS:-}" ]; then
    for t in "${targets[@]}"; do fuzz build --sanitizer "$sanitizer" "$t"; done
else
    fuzz build --sanitizer "$sanitizer"
fi
echo "== built in $(($(date +%s) - start)) s"

logs=fuzz/target/logs
mkdir -p "$logs"
failed=()
summary=()
for t in "${targets[@]}"; do
    work="fuzz/target/corpus/$t"
    mkdir -p "$work" "fuzz/corpus/$t" "fuzz/artifacts/$t"
    echo "== $t: ${secs} s"
    set +e
    fuzz run --sanitizer "$sanitizer" "$t" "$work" "fuzz/corpus/$t" -- \
        -max_total_time="$secs" -dict=fuzz/request.dict -rss_limit_mb=2048 \
        -max_len="$max_len" -timeout="$timeout_s" -print_final_stats=1 \
        >"$logs/$t.log" 2>&1
    rc=$?
    set -e
    # The last status line: "#<execs> DONE|pulse|NEW ... cov: N ft: N corp: N/size ... exec/s: N".
    last=$(grep -E '^#[0-9]+' "$logs/$t.log" | tail -n 1 || true)
    execs=$(grep -E '^stat::number_of_executed_units:' "$logs/$t.log" | awk '{print $2}' || true)
    rate=$(grep -E '^stat::average_exec_per_sec:' "$logs/$t.log" | awk '{print $2}' || true)
    cov=$(sed -nE 's/.* cov: ([0-9]+).*/\1/p' <<<"$last")
    ft=$(sed -nE 's/.* ft: ([0-9]+).*/\1/p' <<<"$last")
    corp=$(sed -nE 's/.* corp: ([0-9]+\/[0-9A-Za-z]+).*/\1/p' <<<"$last")
    line="$t: ${execs:-?} executions, ${rate:-?} exec/s, cov ${cov:-?}, ft ${ft:-?}, corpus ${corp:-?}"
    if [ "$rc" -ne 0 ]; then
        line="$line: FAILED (exit $rc)"
        failed+=("$t")
        grep -E 'panicked at|ERROR: libFuzzer|SUMMARY:|Test unit written to' "$logs/$t.log" | head -n 8 || true
        artifact=$(sed -nE 's/.*Test unit written to (.*)$/\1/p' "$logs/$t.log" | tail -n 1)
        [ -n "$artifact" ] && echo "   reproduce: cargo fuzz run $t ${artifact#"$PWD/"}"
        echo "   full log: $logs/$t.log"
    fi
    echo "   $last"
    echo "   $line"
    summary+=("$line")
    if [ "$rc" -eq 0 ] && [ "${FUZZ_MERGE:-0}" = 1 ]; then
        # Every input of the committed and the new corpus with the features it reaches,
        # then the seeds plus a small set covering them all (fuzz/minimize.py).
        scratch="fuzz/target/merge/$t"
        rm -rf "$scratch" "$scratch.control" && mkdir -p "$scratch"
        # With every check on: an input that fails one is left out of the committed corpus.
        if (
            unset FUZZ_SKIP_CHECKS
            fuzz run --sanitizer "$sanitizer" "$t" "$scratch" "fuzz/corpus/$t" "$work" -- \
                -set_cover_merge=1 -use_counters=0 -merge_control_file="$scratch.control" \
                -max_len="$max_len" -timeout="$timeout_s" -rss_limit_mb=2048 \
                >"$logs/$t.merge.log" 2>&1
        ); then
            python3 fuzz/minimize.py "$scratch.control" "fuzz/corpus/$t" | sed 's/^/   /'
        else
            echo "   merge failed (see $logs/$t.merge.log): fuzz/corpus/$t unchanged"
        fi
    fi
done

echo "== summary ($(($(date +%s) - start)) s in all)"
printf '   %s\n' "${summary[@]}"
if [ "${#failed[@]}" -ne 0 ]; then
    echo "== crashes in: ${failed[*]} (inputs under fuzz/artifacts/; see fuzz/README.md)" >&2
    exit 1
fi
