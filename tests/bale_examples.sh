#!/usr/bin/env bash
# The bale examples (docs/bales.md, section 4): `culm check` of each places its fill and
# sizes its compaction (exit 0, a compaction, elements within its tier: bale-s about 2e4,
# bale-m 2e5, bale-long 1e5 to 3e5, bale-l 1e6; at most 1 KiB an element), and bale-s runs
# for 3 ms: the fill settles from rest, no bond breaks and nothing explodes (kinetic energy
# below 1e-3 J, ten times the free fall's M (g t)^2 / 2 = 8.7e-5 J of its 0.2 kg), and
# tools/plot_compaction.py draws the run.
#   tests/bale_examples.sh CULM
set -euo pipefail
culm=$1
src=$(cd "$(dirname "$0")/.." && pwd)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
num() { sed -n "s/.*\"$2\":\([-0-9.e+]*\).*/\1/p" <<< "$1"; }
within() {  # NAME KEY VALUE LO HI
  if ! awk -v v="$3" -v lo="$4" -v hi="$5" 'BEGIN { exit !(v >= lo && v <= hi) }'; then
    echo "bale_examples: $1: $2 = $3, expected within [$4, $5]" >&2
    exit 1
  fi
}
for spec in "bale-s 1.5e4 2.5e4" "bale-m 1.5e5 2.5e5" "bale-long 1e5 3e5" "bale-l 8e5 1.2e6"; do
  read -r name lo hi <<< "$spec"
  json=$("$culm" check "$src/examples/$name.toml" --json | tail -1)
  grep -q '"kind":"compaction"' <<< "$json" || { echo "bale_examples: $name: not a compaction: $json" >&2; exit 1; }
  within "$name" elements "$(num "$json" elements)" "$lo" "$hi"
  # memory: at most 1 KiB an element after the first neighbour build
  within "$name" bytes_per_element "$(awk -v b="$(num "$json" bytes)" -v n="$(num "$json" elements)" 'BEGIN { print b / n }')" 100 1024
  echo "bale_examples: $name: $(num "$json" elements) elements, $(num "$json" steps) steps"
done
# bale-s for 3 ms
out=$("$culm" compact "$src/examples/bale-s.toml" --out "$tmp/s" --set simulation.duration=0.003 --threads 2 --json --quiet | tail -1)
within bale-s bonds_broken "$(num "$out" bonds_broken)" 0 0
within bale-s kinetic_energy_J "$(num "$out" kinetic_energy_J)" 0 1e-3
/usr/bin/python3 "$src/tools/plot_compaction.py" "$tmp/s" "$tmp/s.png" > /dev/null
test -s "$tmp/s.png"
echo "bale_examples: bale-s ran 3 ms and was plotted"
