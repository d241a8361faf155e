#!/usr/bin/env bash
# The product as users get it: builds the wheel, installs it (not editable) with its test extra into a
# fresh venv, and from a folder outside the checkout, with no PYTHONPATH, runs the README's commands (the
# default job `mtjsim` included) and then the test suite against the installed package (pytest
# --import-mode=importlib on the checkout's tests/; conftest checks the package does not come from the
# checkout). Prints the venv's python on the last line of stdout for the VM stage. Arguments go to pytest.
#
# The dependencies are installed at the versions of ci/constraints.txt (the last green run's; moved on by
# ci/update-constraints.sh); MTJSIM_CONSTRAINTS= (empty) installs the newest versions pyproject.toml
# allows instead, as a user's pip does. Each test has a time limit (pytest-timeout, --timeout: generous, for a
# loaded 2-core machine; longer than the tests' own subprocess limits, which say more when they fire): a hung
# test fails with its traceback and names itself, and the rest of the suite still runs.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
constraints=${MTJSIM_CONSTRAINTS-$root/ci/constraints.txt}
pip_constraints=()
[[ -z $constraints ]] || pip_constraints=(-c "$constraints")
work=${MTJSIM_WHEEL_WORK:-$(mktemp -d /tmp/mtjsim-wheel.XXXXXX)}
rm -rf "$root/build"  # setuptools copies an earlier build's build/lib into the wheel, removed modules included
python3 -m pip wheel --quiet --no-deps -w "$work/dist" "$root" >&2
wheel=$(ls "$work"/dist/mtjsim-*.whl)
python3 -m venv "$work/venv"
"$work/venv/bin/python" -m pip install --quiet --upgrade pip >&2
"$work/venv/bin/python" -m pip install --quiet "${pip_constraints[@]}" "$wheel[test]" >&2
cd "$work"
unset PYTHONPATH
export PATH="$work/venv/bin:$PATH" MTJSIM_CACHE="$work/cache"
echo "wheel-stage: $(mtjsim --version) from $wheel, in $work" >&2
mtjsim --help >/dev/null
mtjsim scenarios >&2
mtjsim run example1 --set timing.duration=2 --out "$work/out/run" >&2
mtjsim >&2  # the README's first command's job: the default (the paper's Example 1 over the bus), into ./out/paper
test -s out/paper/example1.html
python "$root/bench/__main__.py" --quick --json "$work/out/bench.json" >&2  # figures only: fails only on an error
MTJSIM_TEST_INSTALLED=1 python -m pytest --import-mode=importlib -p no:cacheprovider --rootdir "$root" \
  -c "$root/pyproject.toml" --timeout 1800 --timeout-method=signal --durations=15 "$root/tests" "$@" >&2
echo "$work/venv/bin/python"
