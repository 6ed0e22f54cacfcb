#!/usr/bin/env bash
# The ROS-free core on CPython 3.12: create or reuse the venv .venv312/, install the lock
# requirements/core312.txt (the ROS-free runtime and the test runner, compiled for 3.12; the
# ROS 2 Jazzy wheels exist for 3.11 only) and the four packages of src/ (editable, --no-deps),
# then run the ROS-free tests below and `hyst sim --t-end 1` with it.
#
# The interpreter: PYTHON312 if set, else python3.12 from PATH (a pyenv shim that does not run
# for the selected pyenv version is resolved through pyenv to its 3.12 install). Without one
# it prints a SKIPPED line and exits 0. Re-running is cheap: the install is skipped while a
# hash of the lock, the packages' setup.py/setup.cfg/package.xml, this script and the Python
# version matches the stamp kept in .venv312/. CORE312_FORCE=1 reinstalls anyway. Extra
# arguments go to pytest.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
venv="$root/.venv312"
stamp="$venv/.core312-stamp"
packages=(src/hyst_node_common src/hyst_sim src/adaptive_ctrl src/hyst_lab)
# The ROS-free tests (none needs rclpy; `-m 'not ros'` keeps out any that is marked): the core,
# sweep and tune with their CLI, the `hyst sim` CLI tests and reading bags written by rosbags
# and mcap-ros2-support. Kept small: CI pays the fresh install (about
# 50 s) and the kernels' numba compile every time. Left out (prefixes of node ids), as the
# longest runs of the readable loop: the paper example's claims of test_controllers (its 20 s
# runs; test_kernel's test_paper_example_20s runs them too and compares the 3.12-compiled
# kernels with them bit for bit), the same against numpy's rounding and the low-gain sign study.
tests=(
    tests/unit/core
    tests/unit/lab/test_sweep.py
    tests/unit/lab/test_tune.py
    tests/unit/lab/test_cli.py::test_sim_json_has_the_documented_keys
    tests/unit/lab/test_cli.py::test_sim_table_lists_both_methods
    tests/unit/lab/test_cli.py::test_bad_parameter_file_fails_with_named_parameter
    tests/unit/lab/test_cli.py::test_model_mismatch_is_noted
    tests/unit/lab/test_analyze_foreign_bags.py
    --deselect tests/unit/core/test_kernel.py::test_paper_example_20s_against_numpy_rounding
    --deselect tests/unit/core/test_controllers.py::test_low_gains_printed_vs_corrected
    --deselect tests/unit/core/test_controllers.py::test_paper_example
    --deselect tests/unit/core/test_controllers.py::test_determinism_bit_identical
)

die() {
    echo "core312: $*" >&2
    exit 1
}

# Print the path of a CPython 3.12 interpreter, or nothing.
find_python312() {
    local py
    if [ -n "${PYTHON312:-}" ]; then
        echo "$PYTHON312"
        return
    fi
    command -v python3.12 >/dev/null 2>&1 || return 0
    # sys.executable pins the real interpreter behind a shim.
    if py="$(python3.12 -c 'import sys; print(sys.executable)' 2>/dev/null)" && [ -n "$py" ]; then
        echo "$py"
        return
    fi
    # A pyenv shim runs only for the selected versions: ask pyenv for its 3.12 install.
    if command -v pyenv >/dev/null 2>&1; then
        local version
        version="$(pyenv whence python3.12 2>/dev/null | tail -n 1)"
        if [ -n "$version" ] && py="$(pyenv prefix "$version" 2>/dev/null)/bin/python3.12" \
            && "$py" -c '' >/dev/null 2>&1; then
            echo "$py"
        fi
    fi
}

py="$(find_python312)"
if [ -z "$py" ]; then
    echo 'core312: SKIPPED: no python3.12 on PATH (set PYTHON312=/path/to/python3.12)'
    exit 0
fi
"$py" -c 'import sys; sys.exit(sys.implementation.name != "cpython" or sys.version_info[:2] != (3, 12))' \
    || die "$py is not CPython 3.12"

inputs=(requirements/core312.txt scripts/core312.sh)
for p in "${packages[@]}"; do
    inputs+=("$p/setup.py" "$p/setup.cfg" "$p/package.xml")
done
for f in "${inputs[@]}"; do
    [ -f "$f" ] || die "missing $f"
done

# One installer at a time per checkout (test.sh may run twice at once in a shared tree).
if command -v flock >/dev/null 2>&1; then
    exec 9>"${TMPDIR:-/tmp}/core312-$(echo "$root" | sha256sum | cut -c1-16).lock"
    flock 9
fi

if [ -e "$venv" ]; then
    if ! "$venv/bin/python" -c '' >/dev/null 2>&1 \
        || ! grep -qF -- "$venv" "$venv/bin/activate" 2>/dev/null; then
        echo "core312: $venv is broken or was moved, recreating it" >&2
        rm -rf "$venv"
    fi
fi
if [ ! -x "$venv/bin/python" ]; then
    "$py" -m venv "$venv" || die 'python3.12 -m venv failed'
    rm -f "$stamp"
fi

want="$(
    {
        "$venv/bin/python" -c 'import sys; print(sys.version)'
        sha256sum "${inputs[@]}"
    } | sha256sum | cut -d' ' -f1
)"
if [ "${CORE312_FORCE:-0}" = 1 ] || [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    log="$(mktemp)"
    trap 'rm -f "$log"' EXIT
    pip_quiet() {
        if ! "$venv/bin/python" -m pip --disable-pip-version-check -q "$@" >"$log" 2>&1; then
            grep -v 'is ignored: it is neither a file nor a directory' "$log" >&2 || true
            die "pip $* failed"
        fi
    }
    echo "core312: installing requirements/core312.txt and the packages into .venv312 ($("$py" -V))" >&2
    rm -f "$stamp"
    pip_quiet install -r requirements/core312.txt
    editables=()
    for p in "${packages[@]}"; do
        editables+=(-e "$p")
    done
    pip_quiet install --no-build-isolation --use-pep517 --no-deps "${editables[@]}"
    echo "$want" >"$stamp"
fi

# Only .venv312 on the path: nothing of the 3.11 venv (env.sh may have activated it).
run() {
    env -u VIRTUAL_ENV -u PYTHONPATH -u PYTHONHOME PATH="$venv/bin:/usr/local/bin:/usr/bin:/bin" \
        MPLBACKEND=Agg "$@"
}
run "$venv/bin/python" -c 'import importlib.util, sys
sys.exit(importlib.util.find_spec("rclpy") is not None and "rclpy is importable in .venv312")'

failed=()
echo "core312: pytest on $("$venv/bin/python" -V)"
run "$venv/bin/python" -m pytest -q -n "${HYST_TEST_WORKERS:-2}" -m 'not ros' "${tests[@]}" "$@" || failed+=(pytest)
echo 'core312: hyst sim --t-end 1'
run "$venv/bin/hyst" sim --t-end 1 || failed+=('hyst sim')
if [ "${#failed[@]}" -gt 0 ]; then
    die "FAILED: ${failed[*]}"
fi
echo "core312: OK ($("$venv/bin/python" -V))"
