# Source me: activates the project venv, the colcon overlay and the loopback-only DDS settings.
# Real-robot users on a LAN override ROS_AUTOMATIC_DISCOVERY_RANGE (e.g. SUBNET) after sourcing.
_bb_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
. "$_bb_root/.venv/bin/activate"
if [ -f "$_bb_root/install/setup.bash" ]; then
  # colcon's setup scripts read unset variables; relax nounset while sourcing.
  case $- in *u*) _bb_nounset=1; set +u;; esac
  # shellcheck disable=SC1091
  . "$_bb_root/install/setup.bash"
  [ -n "${_bb_nounset:-}" ] && set -u
fi
# ament_index must see the wheels' own packages (message packages) installed into the venv.
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VIRTUAL_ENV"
# DDS stays on loopback; every run gets its own domain unless the caller chose one.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 90) + 10 ))}"
export MPLBACKEND=Agg
# numpy's AVX-512 exp/arctan2 round differently from the C library: the batched engine would
# not reproduce the scalar runner (balancebot_sim/numerics.py). Kept if the caller set either.
if [ -z "${NPY_DISABLE_CPU_FEATURES+x}" ] && [ -z "${NPY_ENABLE_CPU_FEATURES+x}" ]; then
  export NPY_DISABLE_CPU_FEATURES=X86_V4
fi
# OpenBLAS's AVX-512 kernels round the LQR design differently from the Haswell ones (same file).
if [ -z "${OPENBLAS_CORETYPE+x}" ] && grep -qw avx2 /proc/cpuinfo 2>/dev/null; then
  export OPENBLAS_CORETYPE=Haswell
fi
unset _bb_root _bb_nounset
