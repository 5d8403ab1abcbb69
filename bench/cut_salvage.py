# A mocapdb file cut short at given fractions of its size, each salvaged:
#   python3 bench/cut_salvage.py DB BINARY FRACTION...
# Per fraction: whether the cut file opens (`verify` exit), salvage's exit,
# the clips salvaged of the file's, and the first problem line. Works on
# copies in /tmp/cut_salvage/. docs/CLI.md (`salvage`) has the results.
import os, shutil, subprocess, sys

def run(cmd):
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return p.returncode, p.stdout, p.stderr

def main():
    src, binary, fractions = sys.argv[1], sys.argv[2], [float(f) for f in sys.argv[3:]]
    work = '/tmp/cut_salvage'
    shutil.rmtree(work, ignore_errors=True); os.makedirs(work)
    rc, out, _ = run([binary, 'ls', src, '--json'])
    total = sum(1 for line in out.splitlines() if line.strip().startswith('{'))
    for f in fractions:
        cut = os.path.join(work, 'cut.mocapdb'); copy = os.path.join(work, 'copy.mocapdb')
        for p in (cut, copy, cut + '-lock', copy + '-lock'):
            if os.path.exists(p): os.remove(p)
        shutil.copyfile(src, cut)
        size = os.path.getsize(cut)
        os.truncate(cut, int(size * f) // 4096 * 4096)
        vrc, _, _ = run([binary, 'verify', cut])
        src_rc, out, err = run([binary, 'salvage', cut, copy])
        salvaged = -1
        for line in out.splitlines():
            if line.startswith('salvaged '): salvaged = int(line.split()[1])
        problem = next((l for l in out.splitlines() if l.startswith('problem:')), err.strip())
        print(f'{f:.2f}: verify exit {vrc}, salvage exit {src_rc}, {salvaged} of {total} clips; {problem[:240]}')

main()
