#!/usr/bin/env bash
# cargo-mutants over the report layer and the assembly: every mutant cargo-mutants can make
# of src/report/ and src/assembly/ (or the files given), each built and tested in a scratch
# copy of the tree that starts from this tree's warm target directory.
#
# Usage: bash ci/mutants.sh [SHARD] [FILE...]
#   SHARD  k/n: test the k-th of n round-robin shards only (default 0/1: all of them);
#   FILE   source files to mutate (default: src/report/*.rs src/assembly/*.rs).
# Needs `cargo install cargo-mutants --locked`. Not part of .ci/run: with ~800 mutants at
# 30-60 s each (an incremental release build of the crate and the test binaries below) the
# whole set takes hours on 2 cores; shard it across machines or runs.
#
# Only the test binaries that exercise these stages run for each mutant (the transport
# tests cannot see an assembly or indicator mutant that these miss): report,
# assembly_reference, excavator_model, paper, pipeline, properties, and the crate's unit
# tests; MUTANT_TESTS="--lib --test report ..." narrows or widens that set, MUTANT_JOBS
# runs that many mutants at once. Results: target/mutants/mutants.out/{caught,missed,
# timeout,unviable}.txt.
#
# The same mutants from one build: `python3 ci/mutants_schemata.py` (every mutant behind a
# run-time switch, one check and one build of the whole set, then only the tests per
# mutant); this script stays the reference it is checked against.
set -euo pipefail
cd "$(dirname "$0")/.."
shard=${1:-0/1}
shift || true
files=("$@")
if [[ ${#files[@]} == 0 ]]; then files=(src/report/*.rs src/assembly/*.rs); fi
args=()
for f in "${files[@]}"; do args+=(--file "$f"); done

command -v cargo-mutants >/dev/null || {
  echo "cargo-mutants missing: cargo install cargo-mutants --locked" >&2
  exit 2
}
# Incremental builds of the crate itself (the dependencies stay as built in target/).
export CARGO_PROFILE_RELEASE_INCREMENTAL=true
mkdir -p target/mutants
exec cargo mutants "${args[@]}" \
  --shard "$shard" \
  --copy-target=true \
  --profile release \
  --baseline skip \
  --timeout 300 \
  --build-timeout 900 \
  --jobs "${MUTANT_JOBS:-1}" \
  --output target/mutants \
  -- ${MUTANT_TESTS:---lib --test report --test assembly_reference --test excavator_model --test paper --test pipeline --test properties}
