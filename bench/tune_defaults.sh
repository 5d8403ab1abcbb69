#!/usr/bin/env bash
# Measures retrieval quality (leave-one-out eval) for the choices that
# matter, on a database already holding the dev data:
#   bench/tune_defaults.sh DB [TAG]
# Each line: configuration, then eval's overall JSON. Rebuilds DB in place.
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
run "isomap d8 k10 n3000 dtw band0.1" --method isomap --dims 8
run "isomap d12" --method isomap --dims 12
run "isomap d8 erp" --method isomap --dims 8 --distance erp
run "isomap d8 band0.2" --method isomap --dims 8 --band 0.2
run "pca d8" --method pca --dims 8
run "pca d12" --method pca --dims 12
run "raw 144 dtw" --method raw
run "isomap d8 k15" --method isomap --dims 8 --neighbors 15
run "isomap d8 fps 15" --method isomap --dims 8 --fps 15
