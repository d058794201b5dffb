#!/usr/bin/env bash
# `cmake --install` into a scratch prefix, then the installed culm on its installed
# examples: it runs from outside the source and build trees, and its calibration finds the
# installed plot script (the report shows the plots).
#   tests/install_check.sh BUILD_DIR
set -euo pipefail
build=$(cd "$1" && pwd)
prefix=$(mktemp -d)
trap 'rm -rf "$prefix"' EXIT
cmake --install "$build" --prefix "$prefix" > "$prefix/install.log"
for f in bin/culm share/culm/tools/plot_calibration.py share/culm/tools/plot_curves.py \
         share/culm/examples/internode.toml share/doc/culm/LICENSE share/doc/culm/docs/decks.md; do
  test -e "$prefix/$f" || { echo "install_check: $f was not installed" >&2; exit 1; }
done
cd "$prefix"
# ldd's output taken whole first: piped into grep -q, which stops reading at the match,
# ldd could be killed by SIGPIPE and, with pipefail, fail the check though the line matched
libs=$(ldd bin/culm)
if [ -e lib/libculm_omp_env.so ] && ! grep -q "libculm_omp_env.so => $prefix/bin/../lib/" <<< "$libs"; then
  echo "install_check: the installed culm does not load the installed libculm_omp_env.so:" >&2
  echo "$libs" >&2
  exit 1
fi
bin/culm --version
bin/culm calibrate share/culm/examples/calibrate-internode.toml --out cal --quiet \
  --set bending.speed=0.2 --set bending.settle_time=0.002 --set bending.stroke=0.003 > cal.log 2>&1 || { cat cal.log >&2; exit 1; }
test -s cal/pareto-internode.png || { echo "install_check: the installed calibrate drew no plots:" >&2; grep -i plot cal/report.md >&2; exit 1; }
echo "install_check: installed culm runs and finds its plot script"
