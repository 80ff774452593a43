#!/usr/bin/env bash
# The shipped binary, as the container image builds it (Dockerfile, builder stage): the
# `dist` profile (whole-program optimization), statically linked against glibc
# (crt-static: no dynamic loader and no shared libraries at start-up; docs/performance.md).
# `--target` set to the host's own triple confines the flag to the binary: without it
# cargo would apply it to the build scripts and proc-macros too, which cannot be static.
#
#   ci/build-dist.sh            # -> target/<host>/dist/excavator-dyn (~8 min on 2 cores;
#                               #    under $CARGO_TARGET_DIR if set)
#
# Extra arguments go to cargo (e.g. --bin excavator-dyn). bench/compare_scipy.py times this
# binary when it exists.
set -euo pipefail
cd "$(dirname "$0")/.."
host="$(rustc -vV | sed -n 's/^host: //p')"
RUSTFLAGS="${RUSTFLAGS:+$RUSTFLAGS }-C target-feature=+crt-static" \
  cargo build --profile dist --locked --target "$host" "$@"
bin="${CARGO_TARGET_DIR:-target}/$host/dist/excavator-dyn"
if ! { ldd "$bin" 2>&1 || true; } | grep -Eq 'statically linked|not a dynamic executable'; then
  echo "ci/build-dist.sh: $bin is dynamically linked" >&2
  exit 1
fi
echo "$bin"
