#!/bin/bash
# tools/answers.sh - records the answers tests/test_answers.c holds the emulator to:
# for each configuration below, `tm3 render ARGS -W 32 -H 32` and the stats keys that
# are the board's answers (cycles, counters, the image hash).  Run it only for a
# deliberate change of the model, and say so in the commit:
#     tools/answers.sh build/tm3 > tests/answers.txt
set -euo pipefail
TM3=${1:-build/tm3}
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
echo "# tm3 render ARGS -W 32 -H 32 | the answers (tools/answers.sh; tests/test_answers.c)"
run() {
    "$TM3" render "$@" -W 32 -H 32 --stats "$TMP/x.json" --quiet --no-reference >/dev/null
    python3 - "$TMP/x.json" "$*" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
keys = ['cycles', 'run_cycles', 'triangle_tests', 'node_tests', 'datapath_busy_cycles', 'leaf_tests',
        'token_handovers', 'datapath_bubbles', 'hit_pixels', 'isect_requests', 'isect_records', 'image_hash']
print(sys.argv[2], '|', ' '.join('%s=%s' % (k, d[k]) for k in keys))
PY
}
for sc in landscape-a landscape-b rainstorm sphere tm3-model; do
    for tr in paper exact; do
        for fi in cycle fast; do run $sc --traversal $tr --fidelity $fi; done
        run $sc --traversal $tr --profile enhanced
    done
done
for sc in sphere tm3-model; do for fi in cycle fast; do run $sc --hierarchy off --fidelity $fi; done; done
run sphere --controllers 1
run rainstorm --controllers 6 --traversal exact
run sphere --dir-bits 8 --div-bits 16 --fidelity cycle
run landscape-a --div-bits 20 --profile enhanced --traversal exact
