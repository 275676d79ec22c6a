#!/usr/bin/env bash
# Builds the Python package (pip install of python/, maturin, release) in a venv of its own and
# runs its pytest suite (python/tests). Run by `cargo test --workspace` (tests/python.rs of the
# root crate, which passes ASTRA_BIN, the `astra` binary the suite compares against); runs
# alone too (then it builds nothing else: the CLI comparison uses ASTRA_BIN or target/release/
# astra, and is skipped with a message when neither exists).
#   ASTRA_PY_VENV      the venv (default target/python-venv)
#   ASTRA_PY_TARGET    cargo's target folder for the build (default target/python: a folder of
#                      its own, so that the build does not wait on a cargo that runs it)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$here")
venv=${ASTRA_PY_VENV:-$root/target/python-venv}
python=${PYTHON:-python3}
[ -x "$venv/bin/python" ] || "$python" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$here/requirements-test.txt"
PATH="$venv/bin:$PATH" CARGO_TARGET_DIR=${ASTRA_PY_TARGET:-$root/target/python} \
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-build-isolation --force-reinstall --no-deps "$here"
# From tests/, so that the installed package is imported, not the source folder beside it
# (which lacks the compiled _core).
cd "$here/tests"
exec "$venv/bin/python" -m pytest -q -p no:cacheprovider . "$@"
