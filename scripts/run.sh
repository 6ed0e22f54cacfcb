#!/usr/bin/env bash
# The project's main job: bootstrap, then the experiment CLI, `hyst run` (arguments pass through).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/bootstrap.sh
# shellcheck source=scripts/env.sh
source scripts/env.sh
exec hyst run --report "$@"
