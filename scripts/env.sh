# shellcheck shell=bash
# Source this file (bash): activates the project venv and keeps ROS 2 / DDS on loopback.
#     source scripts/env.sh
# Run scripts/bootstrap.sh first to create .venv/.

_hyst_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ ! -f "$_hyst_root/.venv/bin/activate" ]; then
    echo "env.sh: $_hyst_root/.venv is missing; run scripts/bootstrap.sh first" >&2
    unset _hyst_root
    return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
source "$_hyst_root/.venv/bin/activate"

# DDS: Fast DDS with the project's loopback-only profile, discovery limited to this host.
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
export FASTRTPS_DEFAULT_PROFILES_FILE="$_hyst_root/config/fastdds_loopback.xml"
export FASTDDS_DEFAULT_PROFILES_FILE="$FASTRTPS_DEFAULT_PROFILES_FILE"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# A domain of this shell's own (1..100, never the default 0) unless one is already chosen.
# HYST_DOMAIN_DEFAULTED=1 tells `hyst run` that the domain was picked here, not chosen by the
# user: it then only starts its search for a free domain there.
if [ -z "${ROS_DOMAIN_ID:-}" ]; then
    export ROS_DOMAIN_ID=$(($$ % 100 + 1))
    export HYST_DOMAIN_DEFAULTED=1
else
    export ROS_DOMAIN_ID
fi

export MPLBACKEND=Agg
unset _hyst_root
