#!/usr/bin/env bash
# Runs the whole test suite: setup when needed, then ruff, mypy over the whole tree, pytest.
# Exits non-zero on any failure. Extra arguments go to pytest (e.g. -k lockstep, -m 'not process').
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
"$root/scripts/setup.sh"
# shellcheck disable=SC1091
source "$root/scripts/env.sh"

status=0
lint_paths=()
for d in src tests scripts benchmarks; do [[ -d $d ]] && lint_paths+=("$d"); done
echo '== ruff check'
ruff check "${lint_paths[@]}" || status=1
echo '== ruff format --check'
ruff format --check "${lint_paths[@]}" || status=1
echo '== mypy (the whole tree, see pyproject.toml)'
mypy || status=1
echo '== pytest'
python -m pytest -p no:cacheprovider --durations=25 -rfER "$@" || status=1
exit $status
