#!/usr/bin/env bash
# The test command (README): installs the project with its test extra, lints, runs the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash ci/install-system.sh
python3 -m pip install --quiet -e '.[test]'
python3 -m ruff check .
python3 -m pytest "$@"
