#!/usr/bin/env bash
# How the index's advantage grows with the database: for each size, a
# scratch database augmented from a real one (`mocapdb bench augment`), then
# `mocapdb bench query` over the same seeded queries for naive / exact /
# one_way / dri. Scratch databases go to $SCRATCH (outside the repository:
# augmented Bandai clips must never be committed) and are removed after.
#   bench/scale.sh SOURCE_DB [SIZES...]        (default sizes: 1000 5000 20000)
#   DISTANCE=erp bench/scale.sh SOURCE_DB 5000     THREADS=1 QUERIES=100 bench/scale.sh ...
set -euo pipefail
SRC=$1; shift
SIZES=${*:-1000 5000 20000}
M=${MOCAPDB:-./build/tools/mocapdb}
SCRATCH=${SCRATCH:-/tmp/mocapdb-scale}
DISTANCE=${DISTANCE:-dtw}
QUERIES=${QUERIES:-200}
THREADS=${THREADS:-0}   # threads per query; 1 = the per-core cost
mkdir -p "$SCRATCH"
for n in $SIZES; do
  db=$SCRATCH/augmented-$n-$DISTANCE.mocapdb
  echo "=== $n clips, distance $DISTANCE"
  "$M" bench augment "$SRC" "$db" --clips "$n" --distance "$DISTANCE" 2>/dev/null
  "$M" bench query "$db" --queries "$QUERIES" --threads "$THREADS"
  rm -f "$db" "$db-lock"
done
