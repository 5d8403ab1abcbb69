#!/bin/bash
# Retrieval of clips the database has never seen, by the commands users run:
# a database without some performance styles (dataset-1: angry, happy, old,
# proud, tired; dataset-2: active), built with the given `build` options,
# queried with every held-out file (`query FILE... --k 10 --json`, embedded
# through the model's out-of-sample extension, not stored). Relevant = a
# stored clip of the same content. Prints P@1 / P@10 per dataset and overall,
# for the index path and the exact scan, and the index's recall against it.
#
# usage: bench/holdout_styles.sh DATA_DIR WORK_DIR [build options...]
#   DATA_DIR: ../shared/data (Bandai files are read there, never copied)
#   WORK_DIR: scratch folder outside the repository (the database goes there)
# needs: a built `mocapdb` on PATH or in $MOCAPDB, python3.
set -euo pipefail
data=$1; work=$2; shift 2
M=${MOCAPDB:-mocapdb}
mkdir -p "$work"
db="$work/holdout.mocapdb"
rm -f "$db" "$db-lock"
held_out='_(angry|happy|old|proud|tired)_|dataset-2_.*_active_'
find "$data/bandai" -name '*.bvh' | sort > "$work/all.txt"
grep -E -v "$held_out" "$work/all.txt" > "$work/kept.txt"
grep -E "$held_out" "$work/all.txt" > "$work/queries.txt"
xargs -a "$work/kept.txt" -d '\n' "$M" import "$db" --tags-from-name bandai > /dev/null
"$M" import "$db" "$data/cmu/bvh" > /dev/null
"$M" import "$db" "$data/cmu/asf-amc" > /dev/null
"$M" build "$db" --retrain --reindex "$@" | tail -1
for mode in auto exact; do
  # a failed query prints its error line and makes query (so xargs: 123) exit non-zero
  xargs -a "$work/queries.txt" -d '\n' "$M" query "$db" --k 10 --json --mode "$mode" > "$work/$mode.jsonl" ||
    [ $? -eq 123 ]
done
python3 - "$work" <<'PY'
import json, os, sys, collections
work = sys.argv[1]
def content(name):  # dataset-{1|2}_{content}_{style}_{NNN}
    parts = os.path.basename(name).split('_')
    return (parts[0][-1], parts[1]) if parts[0].startswith('dataset-') and len(parts) >= 4 else (None, None)
runs = {}
for mode in ('auto', 'exact'):
    with open(os.path.join(work, mode + '.jsonl')) as f:
        runs[mode] = [json.loads(line) for line in f]
exact_by_query = {r['query']['file']: [h['id'] for h in r.get('hits', [])] for r in runs['exact']}
for mode, rows in runs.items():
    acc = collections.defaultdict(lambda: [0, 0.0, 0.0])
    recall = 0.0
    for r in rows:
        ds, c = content(r['query']['file'])
        hits = r.get('hits', [])  # a query that failed has an "error" instead (counted as a miss)
        rel = [h.get('tags', {}).get('content') == c for h in hits]
        for key in (ds, 'all'):
            a = acc[key]; a[0] += 1; a[1] += rel[0] if rel else 0; a[2] += sum(rel) / 10
        want = set(exact_by_query.get(r['query']['file'], []))
        recall += len(want & {h['id'] for h in hits}) / max(len(want), 1)
    cells = ' | '.join(f"dataset-{k if k != 'all' else 'all'} ({a[0]}) P@1 {a[1]/a[0]:.3f} P@10 {a[2]/a[0]:.3f}"
                       for k, a in sorted(acc.items()))
    print(f"{mode:5s} {cells} | recall vs exact {recall/len(rows):.4f} | path {next((r['stats']['path'] for r in rows if 'stats' in r), 'none')}")
PY
