# Seeded damages of a mocapdb file's LMDB meta pages (4 KiB pages), each run through
# `verify` and `salvage` of each given binary:
#   python3 bench/meta_sweep.py DB TRIALS SEED BINARY...
# Works on copies in /tmp/meta_sweep/: first a copy of DB whose last commit tags one clip
# sweep=last, so a salvaged copy holds that tag exactly when it holds the last commit.
# Each trial XORs 1-4 random bytes into the 152 bytes LMDB reads of one meta page (the newer
# or the older, alternately), or overwrites one field: the mark, the page size, a root, the
# last page, the id; every eighth trial cuts 1-5 pages off the file's end instead. Per binary: trials verify refuses (exit 3) or fails to run (other exit),
# salvages that succeed, clips in them, and those holding the last commit.
# docs/CLI.md (`salvage`) has the results.
import os, random, shutil, struct, subprocess, sys

P = 4096
def u64(b, o): return struct.unpack_from('<Q', b, o)[0]

def run(cmd):
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return p.returncode, p.stdout, p.stderr

def clips(binary, db, tag=None):
    cmd = [binary, 'ls', db, '--json'] + (['--tag', tag] if tag else [])
    rc, out, _ = run(cmd)
    if rc != 0: return -1
    return sum(1 for line in out.splitlines() if line.strip().startswith('{'))

def main():
    src, trials, seed, binaries = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4:]
    work = '/tmp/meta_sweep'
    shutil.rmtree(work, ignore_errors=True); os.makedirs(work)
    base = os.path.join(work, 'base.mocapdb')
    shutil.copyfile(src, base)
    rc, _, err = run([binaries[0], 'tag', base, '1', '--tag', 'sweep=last'])
    assert rc == 0, err
    image = open(base, 'rb').read()[:2 * P]
    newest = 0 if u64(image, 144) >= u64(image, P + 144) else P
    total = clips(binaries[0], base)
    rnd = random.Random(seed)
    fields = [(16, 4, 'mark'), (40, 4, 'page size'), (80, 8, 'free-list root'), (128, 8, 'catalog root'),
              (136, 8, 'last page'), (144, 8, 'id')]
    stats = {b: dict(refused=0, failed=0, opened=0, salvaged=0, clips=0, last=0) for b in binaries}
    kinds = {}
    for t in range(trials):
        page = newest if t % 2 == 0 else P - newest
        damaged = bytearray(open(base, 'rb').read())
        if t % 8 == 7:
            cut = rnd.randint(1, 5)
            del damaged[len(damaged) - cut * P:]
            kind = f'cut'
        elif t % 4 < 2:
            for _ in range(rnd.randint(1, 4)):
                damaged[page + rnd.randrange(152)] ^= rnd.randint(1, 255)
            kind = 'bytes'
        else:
            off, width, kind = fields[rnd.randrange(len(fields))]
            v = rnd.getrandbits(8 * width) if rnd.random() < 0.5 else u64(damaged, page + off) ^ (1 << rnd.randrange(8 * width))
            damaged[page + off:page + off + width] = (v & ((1 << (8 * width)) - 1)).to_bytes(width, 'little')
        if kind != 'cut': kind = ('newer ' if page == newest else 'older ') + kind
        kinds[kind] = kinds.get(kind, 0) + 1
        dpath = os.path.join(work, 'damaged.mocapdb')
        open(dpath, 'wb').write(damaged)
        for b in binaries:
            for f in (dpath + '-lock',): 
                if os.path.exists(f): os.remove(f)
            rc, out, err = run([b, 'verify', dpath])
            s = stats[b]
            if os.environ.get("SWEEP_VERBOSE") and rc not in (0, 3): print(kind, 'verify', rc, err.strip())
            if rc == 3: s['refused'] += 1
            elif rc == 0: s['opened'] += 1
            else: s['failed'] += 1
            if rc == 0: continue
            copy = os.path.join(work, 'copy.mocapdb')
            for f in (copy, copy + '-lock'):
                if os.path.exists(f): os.remove(f)
            rc, out, err = run([b, "salvage", dpath, copy])
            if os.environ.get("SWEEP_VERBOSE"): print(kind, [l for l in out.splitlines() if "meta pages" in l])
            if rc in (0, 3) and os.path.exists(copy):
                s['salvaged'] += 1
                s['clips'] += max(0, clips(b, copy))
                s['last'] += int(clips(b, copy, 'sweep=last') == 1)
            assert open(dpath, 'rb').read() == bytes(damaged), 'source written'
    print(f'{trials} trials on {src} ({total} clips), seed {seed}: ' + ', '.join(f'{k} {v}' for k, v in sorted(kinds.items())))
    for b in binaries:
        s = stats[b]
        print(f'{b}: verify exit 3 {s["refused"]}, other failure {s["failed"]}, ok {s["opened"]}; '
              f'salvage wrote {s["salvaged"]} copies ({s["clips"]} clips, {s["last"]} with the last commit)')

main()
