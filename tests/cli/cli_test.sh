#!/usr/bin/env bash
# The mocapdb command line on the CMU fixtures: what tools/ decides itself
# (argument checks, exit codes, notes), which the engine's suites cannot see.
# Usage: cli_test.sh MOCAPDB_BINARY FIXTURES_DIR
set -u
bin=$1
fixtures=$2
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
db=$work/t.mocapdb
failed=0

fail() { echo "FAIL: $*"; failed=1; }
# expect CODE CMD...: the command exits CODE (stdout/stderr kept in $work/out, $work/err)
expect() {
  local want=$1; shift
  "$@" >"$work/out" 2>"$work/err"
  local got=$?
  [ "$got" = "$want" ] || fail "exit $got, expected $want: $* ($(head -c 300 "$work/err"))"
}

expect 0 "$bin" import "$db" "$fixtures/cmu/bvh" --tag kind=cmu
expect 0 "$bin" build "$db"
n=$("$bin" ls "$db" --json | grep -c '"id":')
[ "$n" -ge 3 ] || fail "expected at least 3 clips, got $n"

# A leading zero is decimal: "010" is clip 10, never octal 8 (rm 010 once removed clip 8),
# and "08" is 8, not a conversion error.
expect 1 "$bin" show "$db" 010
grep -q "clip 10" "$work/err" || fail "show 010 did not look for clip 10: $(cat "$work/err")"
expect 1 "$bin" show "$db" 08
grep -q "clip 8" "$work/err" || fail "show 08 did not look for clip 8: $(cat "$work/err")"
expect 2 "$bin" build "$db" --dims 0100000
expect 1 "$bin" show "$db" 999 3 --json
grep -q '^{"id":3,' "$work/out" || fail "show 999 3 did not show clip 3 after the missing one"
grep -q "show 999: NotFound" "$work/err" || fail "show 999 3: $(cat "$work/err")"
grep -q "1 of 2 ids not shown" "$work/err" || fail "show 999 3: $(cat "$work/err")"
expect 2 "$bin" query "$db" --id 1 --k 2 --tag kind=cmu --not-tag kind=cmu
expect 0 "$bin" show "$db" 03 --json
grep -q '^{"id":3,' "$work/out" || fail "show 03 did not show clip 3: $(head -c 200 "$work/out")"
expect 0 "$bin" query "$db" --id 0003 --k 02 --json
grep -q '^{"query":{"id":3},' "$work/out" || fail "query --id 0003: $(head -c 200 "$work/out")"
[ "$(grep -o '"decided_by"' "$work/out" | wc -l)" = 2 ] || fail "query --k 02: not 2 hits: $(head -c 300 "$work/out")"

# A key given twice is a usage error, not the last value silently.
expect 2 "$bin" query "$db" --id 1 --k 2 --tag kind=a --tag kind=b
grep -q "given twice" "$work/err" || fail "repeated --tag: $(cat "$work/err")"

# Values out of range are usage errors (exit 2), before any work.
expect 2 "$bin" build "$db" --band 2
expect 2 "$bin" build "$db" --dims 0
expect 2 "$bin" build "$db" --method tsne
expect 2 "$bin" build "$db" --sample-frames -1
expect 2 "$bin" build "$db" --no-index --index-only
expect 2 "$bin" query "$db" --id 1 --k 2 --slack 5
expect 2 "$bin" query "$db" --id 1 --k 2 --mode fast
expect 2 "$bin" query "$db" --id 1 --k 2 --hub-weight 1
expect 2 "$bin" import "$db" "$fixtures/cmu/bvh" -j 100000
expect 2 "$bin" import "$db" "$fixtures/cmu/bvh" --tag kind=
expect 2 "$bin" query "$db" --id 1 --k 2 --exact --mode dri
expect 2 "$bin" eval "$db" --tag kind --range 0
expect 2 "$bin" eval "$db" --tag kind --range abc
expect 2 "$bin" import "$db" "$fixtures/cmu/bvh" -j -3
expect 0 "$bin" eval "$db" --tag kind --range 100 --json
# A seed may use all 64 bits (20 digits); one past them is a usage error; leading zeros are decimal.
expect 0 "$bin" eval "$db" --tag kind --sample 2 --seed 18446744073709551615 --json
expect 2 "$bin" eval "$db" --tag kind --sample 2 --seed 18446744073709551616
expect 0 "$bin" show "$db" 0000000000000000000000003 --json
grep -q '^{"id":3,' "$work/out" || fail "show 0000000000000000000000003 did not show clip 3"

# Options of a new model or index, given to a build that keeps both: a note names them.
expect 0 "$bin" build "$db" --dims 4 --references 2
grep -q "note: --dims apply to a new model (add --retrain)" "$work/err" || fail "no model note: $(cat "$work/err")"
grep -q "note: --references apply to a new index (add --reindex)" "$work/err" || fail "no index note: $(cat "$work/err")"
expect 0 "$bin" build "$db" --retrain --dims 4 --json
grep -q "note:" "$work/err" && fail "a note although the model was retrained: $(cat "$work/err")"
[ "$(grep -c '^{.*}$' "$work/out")" = 1 ] || fail "build --json is not one JSON object: $(head -c 300 "$work/out")"

# A first import that commits nothing leaves no database file (nor its lock file) behind;
# one that commits a clip keeps it.
printf 'garbage\n' > "$work/bad.bvh"
fresh=$work/fresh.mocapdb
expect 1 "$bin" import "$fresh" "$work/bad.bvh"
grep -q "bad.bvh:1: expected HIERARCHY" "$work/err" || fail "no file:line error: $(cat "$work/err")"
[ -e "$fresh" ] || [ -e "$fresh-lock" ] && fail "a failed first import left $(ls "$work" | grep fresh)"
grep -q "no database file created" "$work/err" || fail "no 'no database file created': $(cat "$work/err")"
expect 1 "$bin" import "$fresh" "$work/bad.bvh" --strict
[ -e "$fresh" ] && fail "a failed strict first import left the database file"
expect 0 "$bin" import "$fresh" "$work/bad.bvh" "$fixtures/cmu/bvh"
[ -e "$fresh" ] || fail "an import that committed clips left no database file"
grep -q "no database file created" "$work/err" && fail "a first import that committed clips said none: $(cat "$work/err")"
ls "$work" | grep -q 'import-' && fail "a private import file was left: $(ls "$work")"
expect 1 "$bin" import "$db" "$work/bad.bvh"
[ -e "$db" ] || fail "a failed import into an existing database removed it"
grep -q "database unchanged" "$work/err" || fail "no 'database unchanged': $(cat "$work/err")"
# A first import gives the file the mode init and LMDB give one (0664 less the umask).
(umask 002; "$bin" import "$work/mode.mocapdb" "$fixtures/cmu/bvh/131_01.bvh" >/dev/null 2>&1)
[ "$(stat -c %a "$work/mode.mocapdb")" = 664 ] || fail "first import mode $(stat -c %a "$work/mode.mocapdb")"
# A database path that is a symbolic link to a file not there yet: a failed import creates nothing there.
ln -s "$work/target.mocapdb" "$work/link.mocapdb"
expect 1 "$bin" import "$work/link.mocapdb" "$work/bad.bvh"
[ -e "$work/target.mocapdb" ] && fail "a failed import through a dangling link created its target"
[ -e "$work/link.mocapdb-lock" ] && fail "a failed import through a dangling link left a lock file"
ln -s "$work/link.mocapdb" "$work/chain.mocapdb"  # a chain of links: to chain -> link -> target2
rm "$work/link.mocapdb"; ln -s "$work/target2.mocapdb" "$work/link.mocapdb"
expect 1 "$bin" import "$work/chain.mocapdb" "$work/bad.bvh"
[ -e "$work/target2.mocapdb" ] && fail "a failed import through a chain of links created its target"
[ -e "$work/chain.mocapdb-lock" ] && fail "a failed import through a chain of links left a lock file"
rm "$work/link.mocapdb"; ln -s "$work/target.mocapdb" "$work/link.mocapdb"
expect 0 "$bin" import "$work/link.mocapdb" "$fixtures/cmu/bvh/131_01.bvh"
[ -f "$work/target.mocapdb" ] && [ -L "$work/link.mocapdb" ] || fail "an import through a dangling link did not create its target"
# An empty database made by init is kept by a failed import (it existed before).
expect 0 "$bin" init "$work/empty.mocapdb"
expect 1 "$bin" import "$work/empty.mocapdb" "$work/bad.bvh"
[ -e "$work/empty.mocapdb" ] || fail "a failed import removed a database made by init"
# A path the system refuses is an error naming it, not an abort.
expect 1 "$bin" import "$work/$(printf 'a%.0s' $(seq 300)).mocapdb" "$work/bad.bvh"
# Two first imports of one new path at once: both succeed, the clips land once, nothing private is left.
both=$work/both.mocapdb
"$bin" import "$both" "$fixtures/cmu/bvh" >"$work/out1" 2>&1 & pid1=$!
"$bin" import "$both" "$fixtures/cmu/bvh" >"$work/out2" 2>&1 & pid2=$!
wait $pid1 || fail "concurrent first import 1: $(cat "$work/out1")"
wait $pid2 || fail "concurrent first import 2: $(cat "$work/out2")"
[ "$("$bin" ls "$both" --json | grep -c '"id":')" = 3 ] || fail "concurrent first imports: not 3 clips"
ls "$work" | grep -q 'import-' && fail "a private import file was left: $(ls "$work")"

# dump takes --json as the other commands do; its lines are JSON either way.
expect 0 "$bin" dump "$db" --json --table clips
head -1 "$work/out" | grep -q '^{"table":"clips",' || fail "dump --json: $(head -c 200 "$work/out")"

# dump --raw gives every byte of a value: a motion record ends in its seal ("MSL1" and a CRC).
expect 0 "$bin" dump "$db" --table motion --raw
head -1 "$work/out" | grep -q '4d534c31[0-9a-f]\{8\}"}$' || fail "dump --raw cut a value: $(head -c 100 "$work/out")"
grep -q '\.\.\."' "$work/out" && fail "dump --raw still ends a value in ..."

# Output that cannot be written is a failure (a full disk under export > clip.bvh).
"$bin" export "$db" 1 > /dev/full 2>"$work/err"; rc=$?
[ "$rc" = 1 ] || fail "export to a full disk: exit $rc"
grep -q "writing the standard output failed" "$work/err" || fail "no stdout error: $(cat "$work/err")"
"$bin" ls "$db" --json > /dev/full 2>/dev/null && fail "ls --json to a full disk: exit 0"

# Usage errors caught once, before any query: exit 2.
expect 2 "$bin" query "$db" --id 1 2 3 --range 5 --hub-weight 0.5
[ "$(grep -c hub "$work/err")" = 1 ] || fail "--range with --hub-weight: not one line: $(cat "$work/err")"
expect 2 "$bin" tag "$db" 1 --tag 'x y=z'
expect 2 "$bin" import "$db" "$fixtures/cmu/bvh" --tag 'x y=z'
expect 2 "$bin" ls "$db" --tag 'bad key=x'
expect 2 "$bin" import "$db" "$fixtures/cmu/bvh" --tags-from-name '{a'
grep -q "unbalanced '{'" "$work/err" || fail "pattern: $(cat "$work/err")"
expect 2 "$bin" import "$db" "$fixtures/cmu/bvh" --tags-from-name '{a}{b}'
expect 2 "$bin" tag "$db" 1 --tag "$(printf 'k%.0s' $(seq 200))=v"
grep -q "tag key of 200 characters (at most 128)" "$work/err" || fail "long key: $(cat "$work/err")"
expect 2 "$bin" tag "$db" 1 --tag "note=$(printf 'v%.0s' $(seq 300))"
grep -q "value of 300 bytes (at most 256)" "$work/err" || fail "long value: $(cat "$work/err")"

# A directory given as the database is refused without leaving a lock file beside it.
mkdir "$work/folder.mocapdb"
expect 1 "$bin" stats "$work/folder.mocapdb"
grep -q "is a directory" "$work/err" || fail "directory as database: $(cat "$work/err")"
[ -e "$work/folder.mocapdb-lock" ] && fail "a lock file was left beside a directory"

# A database with fewer frames than --sample-frames trains Isomap on all of them; too few for the dims is named.
small=$work/small.mocapdb
expect 0 "$bin" import "$small" "$fixtures/cmu/bvh"
expect 0 "$bin" build "$small" --method isomap
expect 1 "$bin" build "$small" --retrain --fps 0.1
grep -q "training frames at 0.1000 fps, too few for 16 dims" "$work/err" || fail "few frames: $(cat "$work/err")"
expect 1 "$bin" build "$small" --retrain --fps 0.1 --method isomap --dims 2
grep -q "too few for 10 Isomap neighbours" "$work/err" || fail "few frames for the neighbours: $(cat "$work/err")"
expect 1 "$bin" build "$small" --retrain --sample-frames 10
grep -q -- "--sample-frames 10 is too few training frames for 16 dims: raise --sample-frames or lower --dims" "$work/err" || fail "sample-frames limit: $(cat "$work/err")"

# Import names what a manifest did not cover and options that had no effect.
man=$work/man.mocapdb
printf 'file,content\n131_01,walk\nnowhere,run\n' > "$work/tags.csv"
expect 0 "$bin" import "$man" "$fixtures/cmu/bvh" --manifest "$work/tags.csv" --asf "$fixtures/cmu/asf-amc/backflip.asf" --json
grep -q "2 of the files have no manifest row (no manifest tags): .*131_02.bvh and 1 more" "$work/err" || fail "manifest coverage: $(cat "$work/err")"
grep -q "1 manifest row names none of the files: .*tags.csv:3: nowhere" "$work/err" || fail "unused row: $(cat "$work/err")"
grep -q "warning: ASF .*backflip.asf unused: no .amc file among the 3 given" "$work/err" || fail "unused ASF: $(cat "$work/err")"
grep -q '"unused_manifest_rows":\[".*tags.csv:3: nowhere"\],"warnings":\["ASF .*"\],"error":null}$' "$work/out" || fail "import --json: $(cat "$work/out")"
# A missing ASF is refused once, up front; a first import creates no file then.
expect 1 "$bin" import "$work/noasf.mocapdb" "$fixtures/cmu/asf-amc" --asf "$work/none.asf"
grep -q "NotFound: ASF .*none.asf: no such file; no database file created" "$work/err" || fail "missing ASF: $(cat "$work/err")"
[ "$(ls "$work" | grep -c noasf)" = 0 ] || fail "a failed first import left a file: $(ls "$work")"

# SIGTERM (or SIGINT, which a script's background job ignores) during a first import:
# it stops cleanly (exit 143), and leaves no file behind.
mkdir "$work/many"
clip=$(cd "$fixtures/cmu/bvh" && pwd)/131_02.bvh
for i in $(seq 1 400); do ln -s "$clip" "$work/many/c$i.bvh"; done
"$bin" import "$work/int.mocapdb" "$work/many" -j 1 >"$work/out" 2>"$work/err" &
pid=$!
for _ in $(seq 1 200); do ls "$work" | grep -q "int.mocapdb.import-" && break; sleep 0.05; done
kill -TERM "$pid"; wait "$pid"; rc=$?
[ "$rc" = 143 ] || fail "import after SIGTERM: exit $rc ($(cat "$work/err"))"
grep -q "import: Cancelled: import cancelled" "$work/err" || fail "SIGTERM: $(cat "$work/err")"
[ "$(ls "$work" | grep -c int.mocapdb)" = 0 ] || fail "an interrupted first import left a file: $(ls "$work")"

# A damaged clip record: ls and stats go on around it (exit 3, naming it); rm mends the file.
dmg=$work/dmg.mocapdb
expect 0 "$bin" import "$dmg" "$fixtures/cmu/bvh"
expect 0 "$bin" build "$dmg"
off=$(grep -boa "131_02" "$dmg" | head -1 | cut -d: -f1)
# The clip record holds the name twice (name, source path); no other record names it.
[ "$(grep -boa "131_02" "$dmg" | wc -l)" = 2 ] || fail "clip 2's name not found twice in the file"
printf 'X' | dd of="$dmg" bs=1 seek=$((off + 2)) conv=notrunc 2>/dev/null
expect 3 "$bin" ls "$dmg"
grep -q "^2 clips$" "$work/out" || fail "ls around a damaged record: $(cat "$work/out")"
grep -q "1 clip record damaged, not listed (id 2)" "$work/err" || fail "ls damaged: $(cat "$work/err")"
expect 3 "$bin" stats "$dmg" --json
grep -q '"damaged_clip_records":\[2\]' "$work/out" || fail "stats damaged: $(head -c 300 "$work/out")"
expect 0 "$bin" rm "$dmg" 2
expect 0 "$bin" ls "$dmg"
expect 0 "$bin" verify "$dmg"

# A database with a second hard link is refused for writing (LMDB locks each name apart); read-only it opens.
ln "$dmg" "$work/hard.mocapdb"
expect 1 "$bin" import "$work/hard.mocapdb" "$fixtures/cmu/bvh/131_02.bvh"
grep -q "2 hard links" "$work/err" || fail "hard link: $(cat "$work/err")"
expect 1 "$bin" build "$dmg"
grep -q "2 hard links (also .*hard.mocapdb)" "$work/err" || fail "hard link, other name: $(cat "$work/err")"
expect 0 "$bin" ls "$work/hard.mocapdb"
rm "$work/hard.mocapdb"
expect 0 "$bin" import "$dmg" "$fixtures/cmu/bvh/131_02.bvh"

# Nothing of the above changed the clips.
expect 0 "$bin" verify "$db"
[ "$("$bin" ls "$db" --json | wc -l)" = "$n" ] || fail "clip count changed"

[ "$failed" = 0 ] && echo "cli: all checks passed"
exit "$failed"
