#!/usr/bin/env bash
# The project's test command: bootstrap, then lint (ruff check), formatting (ruff format --check),
# type-check (mypy --strict on every module of the four packages), the pytest suite in tests/ by
# tier and the ROS-free core on CPython 3.12 (scripts/core312.sh: its own venv .venv312/, skipped
# with a SKIPPED line where there is no python3.12). Every step runs; the exit status is non-zero
# if any failed.
#
# The tiers (tests/<tier>/, docs/DEVELOPING.md "Tests"): unit and inprocess run on two pytest-xdist
# workers (each test holds a ROS domain of its own); processes and toolchain, which start node
# processes and time real-time loops, run one at a time after them.
#
#     bash scripts/test.sh          everything (what CI runs)
#     bash scripts/test.sh --fast   ruff and the unit and inprocess tiers only (before a commit)
#
# Other arguments go to every pytest call of the suite. HYST_TEST_WORKERS sets the number of
# xdist workers (default 2; core312.sh takes it too).
set -uo pipefail

fast=0
args=()
for arg in "$@"; do
    if [ "$arg" = --fast ]; then
        fast=1
    else
        args+=("$arg")
    fi
done
WORKERS="${HYST_TEST_WORKERS:-2}"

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

# pytest_tier NAME MARKER [PYTEST ARGS...]: one pytest call; exit 5 (no test selected) fails.
pytest_tier() {
    local name="$1" marker="$2"
    shift 2
    echo "==> pytest: $name"
    pytest -q tests -m "$marker" "$@" "${args[@]+"${args[@]}"}"
    local rc=$?
    if [ "$rc" -eq 5 ]; then
        echo "test.sh: pytest ($name) collected no tests"
    fi
    [ "$rc" -eq 0 ] || failed+=("pytest-$name(exit $rc)")
}

if [ "$fast" -eq 0 ]; then
    echo '==> mypy (strict, every module)'
    mypy || failed+=(mypy)
fi

pytest_tier unit+inprocess 'unit or inprocess' -n "$WORKERS"
if [ "$fast" -eq 0 ]; then
    pytest_tier processes+toolchain 'processes or toolchain'
    echo '==> ROS-free core on CPython 3.12 (scripts/core312.sh)'
    bash scripts/core312.sh || failed+=(core312)
fi

if [ "${#failed[@]}" -gt 0 ]; then
    echo "test.sh: FAILED: ${failed[*]}"
    exit 1
fi
if [ "$fast" -eq 1 ]; then
    echo 'test.sh: OK (--fast: ruff check, ruff format, pytest unit and inprocess)'
else
    echo 'test.sh: OK (ruff check, ruff format, mypy, pytest by tier, core312)'
fi
