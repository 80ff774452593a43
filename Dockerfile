# syntax=docker/dockerfile:1
#
# excavator-dyn HTTP service image.
#
#   docker build -t excavator-dyn .
#   docker run --rm -p 8080:8080 excavator-dyn
#
# Two stages: a Rust builder, and a small Debian runtime that holds only the binary, its
# CA bundle and curl (for the HEALTHCHECK). ci/validate-deploy.sh lints this file with
# hadolint and runs the release binary with this file's ENTRYPOINT, CMD and ENV.

# ---------------------------------------------------------------------------------------
# Builder. The tag is pinned to the toolchain CI uses (Cargo.toml's rust-version is the
# floor, 1.85) and to the same Debian release as the runtime, so the glibc the binary links
# against is the one it runs on.
FROM rust:1.95.0-slim-bookworm AS builder

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
WORKDIR /build

# The binary is linked statically against glibc (crt-static), as ci/build-dist.sh builds it:
# no dynamic loader, no shared libraries to map and relocate at start-up (a `run` process
# takes 316 page faults instead of 440, and 0.2-0.6 ms less; docs/performance.md).
# `--target` (the builder's own triple) is what confines the flag to the binary: without
# it cargo would apply it to the build scripts and proc-macros too, which cannot be linked
# statically. Name lookups (`--addr localhost:8080`) go through glibc's built-in `files`
# and `dns` sources, which need no shared library. A static build also gets its code
# ordered (build.rs hands lld src/text-order.txt: the functions a run executes together).
ENV RUSTFLAGS="-C target-feature=+crt-static"

# 1. Dependencies only: the manifest, the lock file and stub targets. This layer (the slow
#    part, a few minutes on two cores) is rebuilt only when Cargo.toml or Cargo.lock
#    change, not on every source edit. Cargo refuses a manifest whose declared
#    [[bench]]/[[test]]/[[example]]/[[bin]] files are missing, so a stub is written for
#    each one the manifest names (criterion benches are declared with harness = false).
COPY Cargo.toml Cargo.lock ./
RUN mkdir -p src \
 && echo 'fn main() {}' > src/main.rs \
 && : > src/lib.rs \
 && awk ' \
      function flush() { \
        if (kind != "" && name != "") { \
          if (path == "") path = (kind == "bench" ? "benches" : kind == "test" ? "tests" : kind == "example" ? "examples" : "src/bin") "/" name ".rs"; \
          print path \
        } \
        kind = ""; name = ""; path = "" \
      } \
      /^\[\[(bench|test|example|bin)\]\]/ { flush(); kind = $0; gsub(/[][]/, "", kind); next } \
      /^\[/ { flush(); next } \
      kind != "" && /^name *=/ { name = $0; sub(/^name *= *"/, "", name); sub(/".*/, "", name) } \
      kind != "" && /^path *=/ { path = $0; sub(/^path *= *"/, "", path); sub(/".*/, "", path) } \
      END { flush() }' Cargo.toml \
    | while read -r stub; do mkdir -p "$(dirname "$stub")"; [ -e "$stub" ] || echo 'fn main() {}' > "$stub"; done \
 && cargo build --profile dist --locked --target "$(rustc -vV | sed -n 's/^host: //p')" \
 # Drop the stub crate's own artifacts (keep the dependencies'): COPY keeps the build
 # context's mtimes, which can be older than the stub build, and cargo would then take
 # the stub binary for up to date.
 && cargo clean --profile dist --locked --target "$(rustc -vV | sed -n 's/^host: //p')" -p excavator-dyn \
 && rm -rf src benches tests examples

# 2. The crate itself: everything the build reads. api/ and web/ hold files that src/
#    include_str!s; benches/ and tests/ are cargo targets the manifest declares. The
#    .dockerignore is an allow-list of exactly these (a directory a branch does not have
#    yet is simply absent), so `COPY . .` sends nothing else.
#    The `dist` profile is `release` with whole-program optimization (Cargo.toml says what
#    it buys and costs); it keeps release's line tables (`debug = 1`): `install -s` strips
#    them and the symbols from the image's copy (12 MB instead of 57 MB; a panic message
#    still names its file and line, a backtrace no longer names functions).
COPY . .
RUN host="$(rustc -vV | sed -n 's/^host: //p')" \
 && cargo build --profile dist --locked --target "$host" \
 # A stub binary prints nothing: make sure the real one was built, and statically linked.
 && "target/$host/dist/excavator-dyn" --version | grep -q '^excavator-dyn ' \
 && { ldd "target/$host/dist/excavator-dyn" 2>&1 || true; } | grep -Eq 'statically linked|not a dynamic executable' \
 && install -s -m 0755 "target/$host/dist/excavator-dyn" /usr/local/bin/excavator-dyn

# ---------------------------------------------------------------------------------------
# Runtime. Same Debian release as the builder (glibc). ca-certificates for any outbound
# TLS a future version needs; curl only for the HEALTHCHECK below, since the binary has no
# probe subcommand of its own (adding `excavator-dyn healthcheck` would let curl go).
FROM debian:bookworm-slim AS runtime

# Versions are not pinned: bookworm's point and security releases replace these packages
# (ca-certificates, curl and its libraries) and remove the old versions from the archive,
# so a pinned version breaks the build within months. The base tag pins the release.
# hadolint ignore=DL3008
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates curl \
 && rm -rf /var/lib/apt/lists/*

# A fixed, non-root uid/gid (10001) that the Kubernetes securityContext names too
# (runAsUser: 10001), with no login shell and no home: the service writes nothing to disk,
# so the root filesystem can be mounted read-only.
RUN groupadd --system --gid 10001 excavator \
 && useradd --system --uid 10001 --gid 10001 --no-create-home --home-dir /nonexistent \
      --shell /usr/sbin/nologin excavator

COPY --from=builder /usr/local/bin/excavator-dyn /usr/local/bin/excavator-dyn

# Logs as one JSON object per line, for log collectors; override with
# EXCAVATOR_DYN_LOG_FORMAT=text for a terminal.
ENV EXCAVATOR_DYN_LOG_FORMAT=json

USER 10001:10001
EXPOSE 8080

# /healthz is liveness (200 while the process serves); /readyz turns 503 while draining,
# which Docker would misread as unhealthy during a normal stop. The port is the CMD's: if
# you change --addr, change this too.
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 \
  CMD ["curl", "--fail", "--silent", "--show-error", "--max-time", "2", "-o", "/dev/null", "http://127.0.0.1:8080/healthz"]

# The service drains on SIGTERM (Docker's default stop signal) for EXCAVATOR_DYN_DRAIN_TIMEOUT_S
# (default 10 s); give `docker stop` a longer grace, e.g. `docker stop -t 30`. The binary runs
# as PID 1 and handles SIGTERM/SIGINT itself; it starts no children, so no init is needed.
ENTRYPOINT ["/usr/local/bin/excavator-dyn"]
CMD ["serve", "--addr", "0.0.0.0:8080"]
