#!/usr/bin/env bash
# Regenerates src/text-order.txt: the functions a command-line run executes, in the order
# callgrind first meets them, which the statically linked build (ci/build-dist.sh, the
# container image) hands to the linker (build.rs: lld's --symbol-ordering-file) so that
# they sit together at the start of the code instead of spread over its 9 MB. A `run`
# process then maps 2.0 MiB of code instead of 5.3 MiB, takes 265 page faults instead of
# 304, and its exit (unmapping them) takes ~0.13 ms instead of ~0.35 (docs/performance.md).
#
#   ci/build-dist.sh && ci/text-order.sh && ci/build-dist.sh
#
# The names are the symbols of that build (mangled); after a toolchain, dependency or
# version change some no longer exist, and the linker skips them: the order degrades, the
# build does not break. Needs valgrind.
set -euo pipefail
cd "$(dirname "$0")/.."
host="$(rustc -vV | sed -n 's/^host: //p')"
bin="${1:-target/$host/dist/excavator-dyn}"
out=src/text-order.txt
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
"$bin" example > "$work/request.json"
valgrind --tool=callgrind --demangle=no --callgrind-out-file="$work/callgrind.out" \
  "$bin" run "$work/request.json" > /dev/null 2> "$work/valgrind.log"
# callgrind names each function once, at its first `fn=(id) name` or `cfn=(id) name`.
sed -n 's/^c\{0,1\}fn=([0-9]*) //p' "$work/callgrind.out" \
  | grep -v '^0x' | awk '!seen[$0]++' > "$out"
echo "$out: $(wc -l < "$out") functions"
