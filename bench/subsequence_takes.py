#!/usr/bin/env python3
"""Subsequence search on long takes made of real clips (bench, not a test).

Writes TAKES takes into WORKDIR (never into the repository: the Bandai files'
licence forbids copies and derivatives there), each the motion of CLIPS
Bandai clips of one skeleton played back to back (the hips' floor position
carried on at each seam, so the actor does not jump), imports and builds
them with the CLI's defaults, then queries with held-out clips (files never
in a take) through `mocapdb query --subsequence --json` and scores where the
matches land:

  P@1 / P@k   the match's middle lies in a segment of the query's content
  chance      the share of take time those segments cover (the P@1 of a
              match placed at random)
  IoU         of the first match with the segment it lands in, when right

Usage: bench/subsequence_takes.py MOCAPDB WORKDIR [--data DIR] [--takes 40]
       [--clips 6] [--queries 200] [--k 10] [--seed 1]
"""
import argparse
import json
import os
import random
import re
import subprocess
import sys

NAME = re.compile(r"dataset-(\d)_(.+)_([a-z]+|not-confident)_(\d+)\.bvh$")


def read_bvh(path):
    with open(path) as f:
        text = f.read()
    head, motion = text.split("MOTION", 1)
    lines = motion.strip().split("\n")
    frame_time = float(lines[1].split(":")[1])
    rows = [l.split() for l in lines[2:] if l.strip()]
    return head, frame_time, rows


def hips_columns(head):
    """Channel columns of the Hips joint's X and Z position."""
    column, joint = 0, None
    for line in head.split("\n"):
        words = line.split()
        if words and words[0] in ("ROOT", "JOINT"):
            joint = words[1]
        elif words and words[0] == "CHANNELS":
            names = words[2:]
            if joint == "Hips":
                return column + names.index("Xposition"), column + names.index("Zposition")
            column += len(names)
    raise ValueError("no Hips joint")


def structure(head):
    """The joints and their channels (offsets differ from actor to actor;
    a take keeps its first clip's)."""
    return [" ".join(l.split()) for l in head.split("\n") if l.split() and l.split()[0] in ("ROOT", "JOINT", "CHANNELS")]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("mocapdb")
    ap.add_argument("workdir")
    ap.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data"))
    ap.add_argument("--takes", type=int, default=40)
    ap.add_argument("--clips", type=int, default=6)
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--matches-per-clip", type=int, default=3)
    a = ap.parse_args()
    bandai = os.path.join(a.data, "bandai")
    files = []
    for d in ("dataset-1", "dataset-2"):
        for f in sorted(os.listdir(os.path.join(bandai, d))):
            m = NAME.match(f)
            if m:
                files.append((os.path.join(bandai, d, f), m.group(2)))
    rng = random.Random(a.seed)
    rng.shuffle(files)
    used = a.takes * a.clips
    if used + a.queries > len(files):
        sys.exit("not enough clips for %d takes of %d and %d queries" % (a.takes, a.clips, a.queries))
    in_takes, queries = files[:used], files[used:used + a.queries]
    takes_dir = os.path.join(a.workdir, "takes")
    os.makedirs(takes_dir, exist_ok=True)
    segments = {}  # take name -> [(begin_s, end_s, content)]
    for t in range(a.takes):
        parts = in_takes[t * a.clips:(t + 1) * a.clips]
        head, frame_time, rows = None, None, []
        spans, x_end, z_end = [], 0.0, 0.0
        for path, content in parts:
            h, ft, r = read_bvh(path)
            if head is None:
                head, frame_time = h, ft
                xc, zc = hips_columns(h)
            elif abs(ft - frame_time) > 1e-9 or structure(h) != structure(head):
                sys.exit(path + ": another skeleton or frame rate")
            x0, z0 = float(r[0][xc]), float(r[0][zc])
            begin = len(rows)
            for row in r:
                row = list(row)
                row[xc] = "%.4f" % (float(row[xc]) - x0 + x_end)
                row[zc] = "%.4f" % (float(row[zc]) - z0 + z_end)
                rows.append(row)
            x_end, z_end = float(rows[-1][xc]), float(rows[-1][zc])
            spans.append((begin * frame_time, len(rows) * frame_time, content))
        name = "take_%03d" % t
        with open(os.path.join(takes_dir, name + ".bvh"), "w") as f:
            f.write(head + "MOTION\nFrames: %d\nFrame Time: %.7f\n" % (len(rows), frame_time))
            for row in rows:
                f.write(" ".join(row) + "\n")
        segments[name] = spans
    db = os.path.join(a.workdir, "takes.mocapdb")
    for suffix in ("", "-lock"):
        if os.path.exists(db + suffix):
            os.remove(db + suffix)
    run = lambda *args: subprocess.run([a.mocapdb, *args], check=True, capture_output=True, text=True).stdout
    run("init", db)
    run("import", db, takes_dir)
    run("build", db)
    out = run("query", db, *[p for p, _ in queries], "--k", str(a.k), "--subsequence", "--matches-per-clip",
              str(a.matches_per_clip), "--json")
    total_time = sum(s[-1][1] for s in segments.values())
    pk = chance = iou = 0.0
    right_first = 0
    seconds = []
    for line, (path, content) in zip(out.strip().split("\n"), queries):
        r = json.loads(line)
        seconds.append(r["stats"]["seconds_search"])
        chance += sum(e - b for s in segments.values() for b, e, c in s if c == content) / total_time
        hits = r["hits"]
        good = 0
        for rank, h in enumerate(hits):
            mid = (h["match"]["begin_seconds"] + h["match"]["end_seconds"]) / 2
            seg = next(((b, e, c) for b, e, c in segments[h["name"]] if b <= mid < e), None)
            ok = seg is not None and seg[2] == content
            good += ok
            if rank == 0 and ok:
                right_first += 1
                mb, me = h["match"]["begin_seconds"], h["match"]["end_seconds"]
                inter = max(0.0, min(me, seg[1]) - max(mb, seg[0]))
                iou += inter / (max(me, seg[1]) - min(mb, seg[0]))
        pk += good / max(1, len(hits))
    n = len(queries)
    p1 = right_first / n
    seconds.sort()
    # Baseline in the same run: the same clips stored one by one, queried
    # whole (the default query): what finding them inside takes costs.
    single = os.path.join(a.workdir, "clips.mocapdb")
    for suffix in ("", "-lock"):
        if os.path.exists(single + suffix):
            os.remove(single + suffix)
    run("init", single)
    run("import", single, *[p for p, _ in in_takes], "--tags-from-name", "bandai")
    run("build", single)
    whole = run("query", single, *[p for p, _ in queries], "--k", str(a.k), "--json")
    b1 = bk = 0.0
    for line, (path, content) in zip(whole.strip().split("\n"), queries):
        hits = json.loads(line)["hits"]
        b1 += bool(hits) and hits[0]["tags"].get("content") == content
        bk += sum(h["tags"].get("content") == content for h in hits) / max(1, len(hits))
    print("subsequence takes: %d takes of %d clips (%.0f s of motion), %d held-out queries, k %d, %d matches per take"
          % (a.takes, a.clips, total_time, n, a.k, a.matches_per_clip))
    print("P@1 %.3f   P@%d %.3f   chance %.3f   IoU of right first matches %.3f   search p50 %.2f ms"
          % (p1, a.k, pk / n, chance / n, iou / max(1, right_first), 1e3 * seconds[len(seconds) // 2]))
    print("baseline, the same clips stored one by one and queried whole: P@1 %.3f   P@%d %.3f" % (b1 / n, a.k, bk / n))


if __name__ == "__main__":
    main()
