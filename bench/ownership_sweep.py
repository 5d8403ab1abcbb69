# Seeded page-ownership damages of a mocapdb (LMDB, 4 KiB pages) file, each run through a
# command of each given binary: python3 bench/ownership_sweep.py DB TRIALS SEED BINARY...
# (CMD=verify|import|rm|tag; import imports IMPORT_FILES, space-separated clips not yet stored,
# e.g. copies of a CMU fixture with one channel value changed). Works on a copy
# (/tmp/own_sweep.mocapdb); storage/FORMAT.md "Page ownership" has the results.
import struct, random, shutil, subprocess, sys, os
P = 4096
def u16(b, o): return struct.unpack_from('<H', b, o)[0]
def u32(b, o): return struct.unpack_from('<I', b, o)[0]
def u64(b, o): return struct.unpack_from('<Q', b, o)[0]
NONE = (1 << 64) - 1
def parse(img):
    m = 0 if u64(img, 144) >= u64(img, P + 144) else P
    free_root, main_root, last = u64(img, m + 80), u64(img, m + 128), u64(img, m + 136)
    tree = {}; runs = []; branches = []; frecs = []
    def walk(pg, owner, catalog=False, free=False):
        if pg == NONE: return
        b = pg * P; tree[pg] = owner
        fl = u16(img, b + 10); lower = u16(img, b + 12)
        n = (lower - 16) // 2
        if fl & 0x20: return
        for i in range(n):
            nd = b + u16(img, b + 16 + 2 * i)
            lo, hi, nf, ks = u16(img, nd), u16(img, nd + 2), u16(img, nd + 4), u16(img, nd + 6)
            if fl & 1:
                if i >= 1: branches.append((b, nd, owner))
                walk(lo | hi << 16 | nf << 32, owner, catalog, free); continue
            data = nd + 8 + ks; size = lo | hi << 16
            if nf & 1:
                first = u64(img, data); runs.append((first, u32(img, first * P + 12), owner))
                if free: frecs.append((first * P + 16, owner))
                continue
            if nf & 2:
                root = u64(img, data + 40)
                if catalog and not nf & 4: walk(root, img[nd + 8:nd + 8 + ks].decode(errors='replace'))
                elif nf & 4: walk(root, owner)
                continue
            if free: frecs.append((data, owner))
    walk(main_root, 'catalog', catalog=True)
    walk(free_root, 'free', free=True)
    listed = set()
    for off, _ in frecs:
        c = u64(img, off); listed.update(u64(img, off + 8 * (k + 1)) for k in range(c))
    return tree, runs, branches, frecs, listed, last
CMD = os.environ.get('CMD', 'verify')
def run(binary, db):
    args = {'verify': [binary, 'verify', db], 'import': [binary, 'import', db] + os.environ.get('IMPORT_FILES', '').split(),
            'rm': [binary, 'rm', db, '9'], 'tag': [binary, 'tag', db, '5', '--tag', 'x=y']}[CMD]
    try:
        r = subprocess.run(args, capture_output=True, text=True, timeout=600)
        return r.returncode, (r.stdout + r.stderr).strip().splitlines()[:1]
    except subprocess.TimeoutExpired: return 'timeout', []
src, trials, seed, bins = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4:]
img = bytearray(open(src, 'rb').read())
tree, runs, branches, frecs, listed, last = parse(img)
print('tree pages', len(tree), 'runs', len(runs), 'branch nodes', len(branches), 'free records', len(frecs), 'listed', len(listed))
rng = random.Random(seed)
kinds = ['run+1', 'free lists a live page', 'free count-1', 'child -> other table leaf', 'child -> free page']
res = {k: {b: {} for b in bins} for k in kinds}
work = '/tmp/own_sweep.mocapdb'
leaves = [p for p, o in tree.items() if u16(img, p * P + 10) & 2 and o not in ('catalog', 'free')]
for kind in kinds:
    for t in range(trials):
        c = bytearray(img)
        if kind == 'run+1':
            first, r, _ = rng.choice([x for x in runs if x[0] + x[1] <= last])
            struct.pack_into('<I', c, first * P + 12, r + 1)
        elif kind == 'free lists a live page':
            off, _ = rng.choice([f for f in frecs if u64(img, f[0]) > 0])
            k = rng.randrange(u64(img, off)); struct.pack_into('<Q', c, off + 8 * (k + 1), rng.choice(leaves))
        elif kind == 'free count-1':
            off, _ = rng.choice([f for f in frecs if u64(img, f[0]) > 0])
            struct.pack_into('<Q', c, off, u64(img, off) - 1)
        else:
            b, nd, owner = rng.choice([x for x in branches if x[2] not in ('catalog', 'free')])
            if kind == 'child -> other table leaf':
                target = rng.choice([p for p in leaves if tree[p] != owner])
            else:
                cand = [p for p in listed if p < len(img) // P and u16(img, p * P + 10) & 2 and u64(img, p * P) == p]
                if not cand: continue
                target = rng.choice(cand)
            struct.pack_into('<HHH', c, nd, target & 0xffff, target >> 16 & 0xffff, target >> 32 & 0xffff)
        for bname in bins:
            open(work, 'wb').write(c)
            if os.path.exists(work + '-lock'): os.remove(work + '-lock')
            rc, first_line = run(bname, work)
            key = 'ok' if rc == 0 else 'refused' if rc in (1, 3) and not any('Segmentation' in l for l in first_line) else 'rc%s' % rc
            res[kind][bname][key] = res[kind][bname].get(key, 0) + 1
for kind in kinds:
    print(kind, {os.path.basename(os.path.dirname(os.path.dirname(b))): v for b, v in res[kind].items()})
