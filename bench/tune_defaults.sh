#!/usr/bin/env bash
# Measures retrieval quality (leave-one-out eval) for the choices that
# matter, on a database already holding the dev data:
#   bench/tune_defaults.sh DB [TAG]
# Each line: configuration, then eval's overall JSON. Rebuilds DB in place.
# The wider sweep (feature weights, scaling, centring, band, d, k, n, seeds,
# length normalisation) runs in-process: bench_quality (bench/quality_bench.cpp);
# its --hub flag adds the round-5 hub-reduction re-rankings (docs/DEFAULTS.md).
set -euo pipefail
DB=$1; TAG=${2:-dataset,content}
M=${MOCAPDB:-./build/tools/mocapdb}
run() {
  local name=$1; shift
  "$M" build "$DB" --retrain "$@" --json > /tmp/tune-build.json
  printf '%s\t%s\n' "$name" "$("$M" eval "$DB" --tag "$TAG" --k 10 --json | python3 -c '
import json,sys; r=json.load(sys.stdin); o=r["overall"]; l=r["overall_large_classes"]
print("P@1 %.3f P@10 %.3f mAP %.3f | large: P@1 %.3f P@10 %.3f | %.2f ms/q, recall %.4f, %s" % (o["precision_at_1"], o["precision_at_k"], o["map"], l["precision_at_1"], l["precision_at_k"], r["mean_query_seconds"]*1e3, r["recall_vs_exact"], r["path"]))')"
}
# Older defaults name every later default they lacked (speed normalisation:
# Round 12, DTW's ERP term: 13, yaw smoothing: 14).
LATER_OFF=(--speed-normalize false --erp-weight 0 --yaw-smoothing 0)
OLD=(--method isomap --dims 8 --velocity-weight 1 --band 0.1 --idle-trim 0 "${LATER_OFF[@]}")
ROUND6=(--dims 12 --velocity-weight 2 --band 0.2 --hub-neighbors 10 "${LATER_OFF[@]}")
run "defaults (pca d16, speed normalisation, yaw smoothing 1 s, velocity weight 1, dtw + erp band 0.1, idle trim 0.5, no hub reduction)"
run "idle trim off" --idle-trim 0
run "idle trim 0.4" --idle-trim 0.4
run "idle trim 0.6" --idle-trim 0.6
run "first defaults (isomap d8, velocity weight 1, band 0.1, no trim)" "${OLD[@]}"
run "round-6 defaults (velocity weight 2, band 0.2, hub reduction 0.25)" "${ROUND6[@]}"
run "pca d12 vw2 band 0.2, no hub reduction (Round 2)" --dims 12 --velocity-weight 2 --band 0.2 "${LATER_OFF[@]}"
run "pca d12 vw1 band 0.2" --dims 12 --band 0.2 "${LATER_OFF[@]}"
run "pca d12 vw1 erp" --dims 12 --distance erp --speed-normalize false --yaw-smoothing 0
run "isomap d8 vw1 band 0.1" --method isomap --dims 8
run "isomap d12 vw1 band 0.1" --method isomap --dims 12 --speed-normalize false
run "pca d8 vw1 band 0.1" --dims 8
