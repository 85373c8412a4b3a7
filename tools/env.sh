# Source this file to get the project's environment: the virtualenv, the
# pip-installed ROS 2 Jazzy wheels, the colcon install tree and the
# loopback-only DDS settings that every test, demo and CI run must use.
#   source tools/env.sh
_snake_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$_snake_root/.venv/bin/activate"
# The ROS wheels keep their share/ directories under the virtualenv prefix.
case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
if [ -f "$_snake_root/ros2_ws/install/setup.bash" ]; then
    # colcon's setup scripts read unset variables; relax nounset while sourcing.
    _snake_nounset=$(set -o | awk '$1=="nounset"{print $2}')
    set +u
    # shellcheck disable=SC1091
    source "$_snake_root/ros2_ws/install/setup.bash"
    [ "$_snake_nounset" = on ] && set -u
    unset _snake_nounset
fi
# DDS stays on this machine's loopback (no multicast to the outside network).
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-37}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# One BLAS thread: the arrays here are small (a few links), and threaded
# OpenBLAS on a shared 2-core machine made batched rollouts ~10x slower.
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
export SNAKE_ROOT="$_snake_root"
unset _snake_root
