#!/usr/bin/env bash
# The Python package (python/): one release wheel built with maturin into a virtual
# environment of its own under target/, then its pytest suite against the release CLI and
# server of the same checkout (target/release/excavator-dyn, built before by .ci/run).
# The wheel shares cargo's target directory, so a second run rebuilds only what changed.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
venv=$root/target/pyenv
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/pip" install -q --disable-pip-version-check "maturin>=1.9,<2" numpy pytest pandas
cargo fmt --manifest-path python/Cargo.toml -- --check
rm -rf target/wheels
CARGO_TARGET_DIR=$root/target "$venv/bin/maturin" build --release --locked \
  -m python/Cargo.toml -i "$venv/bin/python" -o target/wheels
"$venv/bin/pip" install -q --disable-pip-version-check --force-reinstall --no-deps target/wheels/excavator_dyn-*.whl
# pytest (not `python -m pytest`): the working directory stays off sys.path, so the tests
# import the installed wheel, not the source tree.
cd python
EXCAVATOR_DYN_BIN=$root/target/release/excavator-dyn EXCAVATOR_DYN_REQUIRE_TOOLS=1 \
  "$venv/bin/pytest" -q -p no:cacheprovider tests
