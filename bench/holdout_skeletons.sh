#!/bin/bash
# Retrieval of clips captured on another skeleton: the held-out queries of
# bench/holdout_styles.sh rewritten by bench_skeleton_variants (other joint
# placement and proportions, the same motion), each set queried with
# `query FILE... --k 10 --json` against holdout_styles.sh's database.
# Relevant = a stored clip of the same content. Prints P@1 / P@10 per
# dataset and overall, and the queries' median extension residual.
#
# usage: bench/holdout_skeletons.sh WORK_DIR VARIANT...
#   WORK_DIR: the folder a run of bench/holdout_styles.sh left (its database
#             and queries.txt); the rewritten files go to WORK_DIR/variant
#   VARIANT:  a quoted list of GROUP=FACTOR (bench_skeleton_variants), e.g.
#             "" (the files as they are) "arm=1.15" "leg=0.87 root=0.87"
# needs: built `mocapdb` and `bench_skeleton_variants` ($MOCAPDB, $VARIANTS
# or on PATH), python3.
set -euo pipefail -o noglob  # noglob: a variant is split into words, never globbed
if [ $# -lt 2 ] || [ -z "$1" ]; then
  echo "usage: bench/holdout_skeletons.sh WORK_DIR VARIANT..." >&2; exit 2
fi
work=$1; shift
for need in "$work/holdout.mocapdb" "$work/queries.txt"; do
  [ -f "$need" ] || { echo "$need: missing (run bench/holdout_styles.sh DATA $work first)" >&2; exit 1; }
done
M=${MOCAPDB:-mocapdb}
V=${VARIANTS:-bench_skeleton_variants}
for variant in "$@"; do
  rm -rf "$work/variant"
  # shellcheck disable=SC2086  # the variant is a list of words
  xargs -a "$work/queries.txt" -d '\n' "$V" "$work/variant" $variant -- > "$work/variant.log"
  find "$work/variant" -name '*.bvh' | sort > "$work/variant.txt"
  xargs -a "$work/variant.txt" -d '\n' "$M" query "$work/holdout.mocapdb" --k 10 --json > "$work/variant.jsonl" ||
    [ $? -eq 123 ]
  python3 - "$work/variant.jsonl" "${variant:-as recorded}" "$(wc -l < "$work/queries.txt")" <<'PY'
import json, os, sys, collections
def content(name):  # dataset-{1|2}_{content}_{style}_{NNN}
    parts = os.path.basename(name).split('_')
    return (parts[0][-1], parts[1]) if parts[0].startswith('dataset-') and len(parts) >= 4 else (None, None)
acc = collections.defaultdict(lambda: [0, 0.0, 0.0])
residuals = []
with open(sys.argv[1]) as f:
    for line in f:
        r = json.loads(line)
        ds, c = content(r['query']['file'])
        hits = r.get('hits', [])  # a failed query has an "error" instead (counted as a miss)
        rel = [h.get('tags', {}).get('content') == c for h in hits]
        if 'stats' in r:
            residuals.append(r['stats']['residual'])
        for key in (ds, 'all'):
            a = acc[key]; a[0] += 1; a[1] += rel[0] if rel else 0; a[2] += sum(rel) / 10
if acc['all'][0] != int(sys.argv[3]):
    sys.exit(f"{sys.argv[2]}: {acc['all'][0]} answers for {sys.argv[3]} queries")
residuals.sort()
cells = ' | '.join(f"dataset-{k} ({a[0]}) P@1 {a[1]/a[0]:.3f} P@10 {a[2]/a[0]:.3f}" for k, a in sorted(acc.items()))
median = residuals[len(residuals) // 2] if residuals else float('nan')
print(f"{sys.argv[2]}: {cells} | residual p50 {median:.2f}")
PY
done
