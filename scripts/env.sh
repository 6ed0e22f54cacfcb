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

# DDS: Fast DDS with the project's loopback-only profile (UDP on 127.0.0.1, no shared memory).
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
export FASTRTPS_DEFAULT_PROFILES_FILE="$_hyst_root/config/fastdds_loopback.xml"
export FASTDDS_DEFAULT_PROFILES_FILE="$FASTRTPS_DEFAULT_PROFILES_FILE"
# SUBNET (the ROS default), not LOCALHOST: with LOCALHOST rmw_fastrtps replaces the profile's
# transports with its own (shared memory, sockets on every interface); see
# src/hyst_node_common/hyst_node_common/dds_env.py.
export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
unset ROS_LOCALHOST_ONLY ROS_STATIC_PEERS ROS_DISCOVERY_SERVER ROS_SUPER_CLIENT FASTDDS_BUILTIN_TRANSPORTS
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
