#!/usr/bin/env bash
# The review's hand-made mutants of the report layer, criteria, exit codes, streaming and
# assembly, each checked against the suite: a mutant is killed when at least one test fails.
#
# ci/hand-mutants.patch puts every mutant behind a run-time switch (EXCAVATOR_DYN_MUTANT),
# so that ONE instrumented build serves them all; the script applies it, builds the test
# binaries once, runs them with each mutant switched on in turn, and reverts the patch on
# exit. With OLD_REF it also runs the tests as they were at that commit ("before", copied to
# tests/before_*.rs for the run) against the same mutants.
#
# Usage: bash ci/hand-mutants.sh [OLD_REF]     (about 15 min on 2 cores with OLD_REF)
# Not part of .ci/run. Writes target/hand-mutants/{table.md,*.log}.
set -euo pipefail
cd "$(dirname "$0")/.."
old_ref=${1:-}
out=target/hand-mutants
mkdir -p "$out"

mutants=(
  far-theta0-plus-a-theta1     # far-track reaction with θ0 + aθ1 (the near track's)
  far-without-damper           # far-track reaction without its damper term
  crosscheck-divided-by-100    # the reported cross-check / 100
  margin-compared-the-wrong-way  # min_stability_margin as a maximum
  no-lift-off-never-fails      # no_lift_off passes whatever happened
  failed-run-exits-zero        # a run that fails mid-stream exits 0
  indicators-keep-every-sample # O(N) memory in the indicators
  pressures-frozen             # chamber pressures stay at their static values
  j-y-left-out-of-m            # rotational inertia J_y missing from M
  cancellation-ignored         # a client that goes away does not stop its run
)
after=(report assembly_reference paper pipeline excavator_model service)
before=(paper pipeline excavator_model service sparse measure)

git apply --check ci/hand-mutants.patch
git apply ci/hand-mutants.patch
cleanup() {
  git apply -R ci/hand-mutants.patch || echo "could not revert ci/hand-mutants.patch" >&2
  rm -f tests/before_*.rs
}
trap cleanup EXIT

targets=()
for t in "${after[@]}"; do targets+=("--test" "$t"); done
if [[ -n $old_ref ]]; then
  for t in "${before[@]}"; do
    git show "$old_ref:tests/$t.rs" > "tests/before_$t.rs"
    targets+=("--test" "before_$t")
  done
fi
cargo test --release --no-run --lib "${targets[@]}" 2>&1 | tail -3

# Failing tests of one binary: "binary::test" per line ("binary::TIMEOUT" when it hangs).
failures() { # mutant target [filter]
  local m=$1 t=$2 filter=${3:-} log="$out/${1:-none}.$2.log" code=0
  local what=(--test "$t")
  [[ $t == lib ]] && what=(--lib)
  EXCAVATOR_DYN_MUTANT=$m timeout 600 cargo test --release "${what[@]}" -- $filter \
    >"$log" 2>&1 || code=$?
  if [[ $code == 124 ]]; then
    echo "$t::TIMEOUT"
  else
    grep -E '^test .* \.\.\. FAILED$' "$log" | sed -E "s/^test (.*) \.\.\. FAILED$/$t::\1/" || true
  fi
}

echo "== baseline (no mutant): every test passes"
base=""
for t in "${after[@]}" lib; do base+=$(failures "" "$t" "$([[ $t == lib ]] && echo service::streaming)"); done
if [[ -n $old_ref ]]; then for t in "${before[@]}"; do base+=$(failures "" "before_$t"); done; fi
if [[ -n $base ]]; then echo "failing without a mutant: $base"; exit 1; fi

{
  echo "| mutant | before: failing tests | after: failing tests |"
  echo "|---|---|---|"
} > "$out/table.md"
survivors=0
for m in "${mutants[@]}"; do
  echo "== $m"
  got_before="-"
  if [[ -n $old_ref ]]; then
    got_before=""
    for t in "${before[@]}"; do got_before+="$(failures "$m" "before_$t") "; done
  fi
  got_after=""
  for t in "${after[@]}"; do got_after+="$(failures "$m" "$t") "; done
  if [[ $m == cancellation-ignored ]]; then
    got_after+="$(failures "$m" lib service::streaming) "
  fi
  b=$(echo "$got_before" | xargs); a=$(echo "$got_after" | xargs)
  echo "   before: ${b:-none (survives)}"
  echo "   after:  ${a:-none (survives)}"
  [[ -z $a ]] && survivors=$((survivors + 1))
  echo "| \`$m\` | ${b:-survives} | ${a:-survives} |" >> "$out/table.md"
done
echo "== table in $out/table.md; $survivors mutant(s) survive the current tests"
cat "$out/table.md"
[[ $survivors == 0 ]]
