# Sourced by every script: the repo's venv, its ROS share folder, loopback-only DDS.
# Usage: source scripts/env.sh   (after scripts/bootstrap.sh has made the venv)
MOBMANIP_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export MOBMANIP_ROOT
export VIRTUAL_ENV="$MOBMANIP_ROOT/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
# The ROS wheels install share/ (ament index, .msg files) into the venv prefix.
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export PYTHONPATH="$MOBMANIP_ROOT${PYTHONPATH:+:$PYTHONPATH}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Never multicast on the host network; each run picks its own domain unless told.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 90) + 10 ))}"
