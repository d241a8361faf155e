#!/usr/bin/env bash
# Moves ci/constraints.txt forward to the newest versions pyproject.toml allows: builds the wheel, installs
# it with its test extra into a fresh venv as ci/wheel-stage.sh does but without the constraints, and writes
# that venv's `pip freeze` (less mtjsim itself) to ci/constraints.txt, which ci/test.sh and
# ci/wheel-stage.sh install with. Then run the suite (bash ci/test.sh) and commit the file with the code it
# passed with (README, "Tests and benchmarks"). Run it on the kind of machine CI runs on (Linux x86_64, the
# same Python): a freeze names the versions, and these must have wheels there.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out="$root/ci/constraints.txt"
work=$(mktemp -d /tmp/mtjsim-constraints.XXXXXX)
trap 'rm -rf "$work"' EXIT
rm -rf "$root/build"  # an earlier build's build/lib would go into the wheel
python3 -m pip wheel --quiet --no-deps -w "$work/dist" "$root" >&2
wheel=$(ls "$work"/dist/mtjsim-*.whl)
python3 -m venv "$work/venv"
"$work/venv/bin/python" -m pip install --quiet --upgrade pip >&2
"$work/venv/bin/python" -m pip install --quiet "$wheel[test]" >&2
"$work/venv/bin/python" -m pip check >&2
{
  echo "# The versions CI installs (ci/test.sh, ci/wheel-stage.sh: pip install -c this file): the newest that"
  echo "# pyproject.toml allowed on $(date -u +%Y-%m-%d) for $("$work/venv/bin/python" -c 'import platform, sys; print(f"Python {platform.python_version()} on {sys.platform} {platform.machine()}")'),"
  echo "# resolved by ci/update-constraints.sh and committed with the suite's green run on them. Not edited by"
  echo "# hand: run the script, then the suite, then commit."
  "$work/venv/bin/python" -m pip freeze --exclude mtjsim
} >"$out.new"
mv "$out.new" "$out"
echo "update-constraints: $(grep -vc '^#' "$out") packages in $out; now run bash ci/test.sh, then commit it" >&2
