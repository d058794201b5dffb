#!/usr/bin/env bash
# culm set-up on a Debian 12 machine: installs the Debian packages that are missing,
# builds in Release, then either runs the default example or the whole test suite.
#
#   ./setup.sh run   [--backend openmp|serial|kokkos]   build, then culm bend examples/internode.toml
#   ./setup.sh test  [--backend openmp|serial|kokkos]   build, then the whole test suite (ctest)
#   ./setup.sh build [--backend ...]                    build only
#
# The build goes to build/ (openmp) or build-<backend>/ (others).
set -euo pipefail
cd "$(dirname "$0")"

mode=${1:-run}
shift || true
backend=openmp
while [ $# -gt 0 ]; do
  case "$1" in
    --backend) backend=$2; shift 2 ;;
    --backend=*) backend=${1#*=}; shift ;;
    *) echo "setup.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
case "$mode" in run|test|build) ;; *) echo "setup.sh: mode must be run, test or build" >&2; exit 2 ;; esac

packages=(build-essential cmake git libeigen3-dev libhdf5-dev catch2 libtoml11-dev libcli11-dev
          libboost-math-dev libtrilinos-kokkos-dev libopenmpi-dev openmpi-bin python3-matplotlib python3-h5py)
# the tests open the output in ParaView's pvpython and list it with HDF5's h5ls and h5dump
[ "$mode" = test ] && packages+=(paraview python3-paraview xvfb xauth hdf5-tools)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup.sh: installing ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

build=build
[ "$backend" != openmp ] && build=build-$backend
werror=OFF
[ "$mode" = test ] && werror=ON
ref=""
# a non-default backend is compared with the openmp build when there is one
[ "$backend" != openmp ] && [ -x build/cli/culm ] && ref="-DCULM_REFERENCE_BINARY=$PWD/build/cli/culm"
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DCULM_BACKEND="$backend" -DCULM_WERROR=$werror $ref >/dev/null
cmake --build "$build" -j "$(nproc)"

case "$mode" in
  run)
    "$build/cli/culm" bend examples/internode.toml --out out/internode
    /usr/bin/python3 tools/plot_curves.py out/internode/curve.png out/internode/result.h5 --label internode
    echo "setup.sh: wrote out/internode/{result.h5,result.xdmf,curve.csv,curve.png}"
    ;;
  test)
    # matplotlib builds its font cache on first use; built here once, so that tests that
    # plot at the same moment do not race to write it
    /usr/bin/python3 -c "import matplotlib; matplotlib.use('Agg'); import matplotlib.pyplot" 2>/dev/null || true
    (cd "$build" && ctest --output-on-failure -j 1)
    ;;
esac
