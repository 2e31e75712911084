# Source this file (bash or zsh) to use the flap-force workspace:  source ros2_ws/env.sh
# It activates ros2_ws/.venv, puts the ROS wheels' ament resources on AMENT_PREFIX_PATH (wheels mode),
# sources the built workspace (ros2_ws/install/local_setup.*) and keeps DDS discovery on this machine
# unless you chose otherwise (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
# On an apt ROS 2 Jazzy machine, source /opt/ros/jazzy/setup.bash first.
if [ -n "${BASH_SOURCE[0]:-}" ]; then
  _ff_ws="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
else
  _ff_ws="$(cd "$(dirname "$0")" && pwd)"  # zsh
fi
_ff_venv="${FLAP_FORCE_VENV:-$_ff_ws/.venv}"
if [ ! -x "$_ff_venv/bin/python" ] || [ ! -d "$_ff_ws/install" ]; then
  echo "flap-force: workspace not set up; run $_ff_ws/bootstrap first" >&2
  return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
VIRTUAL_ENV_DISABLE_PROMPT=1 . "$_ff_venv/bin/activate"
if [ "${ROS_DISTRO:-}" != "jazzy" ]; then
  case ":${AMENT_PREFIX_PATH:-}:" in
    *":$_ff_venv:"*) ;;
    *) export AMENT_PREFIX_PATH="$_ff_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
  esac
fi
if [ -n "${ZSH_VERSION:-}" ]; then
  . "$_ff_ws/install/local_setup.zsh"
else
  . "$_ff_ws/install/local_setup.bash"
fi
# The suite's executables by name (analyze_bag, reproduce_paper, flap_param, cell_demo, the nodes), for
# machines without `ros2 run`.
for _ff_pkg in flap_force_control flap_force_sim; do
  case ":$PATH:" in
    *":$_ff_ws/install/$_ff_pkg/lib/$_ff_pkg:"*) ;;
    *) export PATH="$_ff_ws/install/$_ff_pkg/lib/$_ff_pkg:$PATH" ;;
  esac
done
unset _ff_pkg
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export FLAP_FORCE_WS="$_ff_ws"
unset _ff_ws _ff_venv
