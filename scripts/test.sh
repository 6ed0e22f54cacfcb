#!/usr/bin/env bash
# The project's test command: bootstrap, then lint (ruff check), formatting (ruff format --check),
# type-check (mypy --strict on every module of the four packages), the pytest suite in tests/
# and the ROS-free core on CPython 3.12 (scripts/core312.sh: its own venv .venv312/, skipped
# with a SKIPPED line where there is no python3.12). Extra arguments go to the suite's pytest.
# Every step runs; the exit status is non-zero if any failed.
set -uo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"

bash scripts/bootstrap.sh || {
    echo 'test.sh: FAILED (bootstrap)'
    exit 1
}
# shellcheck source=scripts/env.sh
source scripts/env.sh || {
    echo 'test.sh: FAILED (env.sh)'
    exit 1
}

failed=()

echo '==> ruff check'
ruff check . || failed+=(ruff)

echo '==> ruff format --check'
ruff format --check . || failed+=(ruff-format)

echo '==> mypy (strict, every module)'
mypy || failed+=(mypy)

echo '==> pytest'
pytest -q tests "$@"
rc=$?
if [ "$rc" -eq 5 ]; then
    echo 'test.sh: pytest collected no tests'
fi
[ "$rc" -eq 0 ] || failed+=("pytest(exit $rc)")

echo '==> ROS-free core on CPython 3.12 (scripts/core312.sh)'
bash scripts/core312.sh || failed+=(core312)

if [ "${#failed[@]}" -gt 0 ]; then
    echo "test.sh: FAILED: ${failed[*]}"
    exit 1
fi
echo 'test.sh: OK (ruff check, ruff format, mypy, pytest, core312)'
