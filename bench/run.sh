#!/bin/bash
# culm throughput benchmark, one command (see bench/README.md):
#
#   bench/run.sh [--quick] [--skip-peers] [--no-build] [--native] [-- BENCH.PY OPTIONS]
#
#   --quick       tiny sizes, one run each, culm only unless the peers are already
#                 installed; installs nothing; < 1 min. Exits non-zero if a culm workload
#                 fails (CI runs this so that the benchmark cannot rot; it is not a test).
#   --skip-peers  culm only; installs nothing
#   --no-build    use the existing build (default: configure and build culm in Release)
#   --native      build culm for this machine's CPU (CULM_NATIVE=ON, -march=native: on
#                 an AVX-512 CPU 8 lanes; results bitwise the same); default: the
#                 portable x86-64 build that README's set-up makes (2 lanes + AVX2 copy)
#   after --, options go to bench/bench.py (--only, --threads, --repeats, --culm, --report)
#
# Environment: BUILD_DIR (default: build, relative to the repository root).
# The full run builds culm, installs missing peers from Debian (liggghts, lammps, yade,
# openmpi-bin, and GNU time for max RSS), runs every workload at 1 and 2 threads / ranks,
# 3 times each, prints the table and writes bench/results/latest.md (about 30+ minutes).
set -euo pipefail
cd "$(dirname "$0")/.."

quick=0 skip_peers=0 build=1 native=OFF
extra=()
while [ $# -gt 0 ]; do
    case "$1" in
        --quick) quick=1 ;;
        --skip-peers) skip_peers=1 ;;
        --no-build) build=0 ;;
        --native) native=ON ;;
        --) shift; extra=("$@"); break ;;
        -h|--help) sed -n '2,19p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "bench/run.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
    esac
    shift
done

BUILD_DIR=${BUILD_DIR:-build}
if [ "$build" = 1 ]; then
    echo "== building culm (Release) in $BUILD_DIR"
    cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release -DCULM_NATIVE=$native >/dev/null
    cmake --build "$BUILD_DIR" -j2 --target culm triad cores
fi
CULM="$BUILD_DIR/cli/culm"
[ -x "$CULM" ] || { echo "bench/run.sh: no culm binary at $CULM" >&2; exit 1; }

as_root() {
    if [ "$(id -u)" = 0 ]; then "$@"
    elif command -v sudo >/dev/null; then sudo "$@"
    else echo "bench/run.sh: need root to run: $*" >&2; return 1
    fi
}

if [ "$quick" = 0 ] && [ "$skip_peers" = 0 ]; then
    missing=()
    command -v liggghts >/dev/null || missing+=(liggghts)
    command -v lmp >/dev/null || missing+=(lammps)
    command -v yade >/dev/null || missing+=(yade)
    command -v mpirun >/dev/null || missing+=(openmpi-bin)
    [ -x /usr/bin/time ] || missing+=(time)
    if [ ${#missing[@]} -gt 0 ]; then
        echo "== installing from Debian: ${missing[*]}"
        if ! { as_root apt-get update && as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y "${missing[@]}"; }; then
            echo "bench/run.sh: could not install ${missing[*]}; the missing peers are left out" >&2
        fi
    fi
fi

args=(--culm "$CULM")
[ "$quick" = 1 ] && args+=(--quick)
[ "$skip_peers" = 1 ] && args+=(--skip-peers)
exec python3 bench/bench.py "${args[@]}" "${extra[@]}"
