#!/usr/bin/env python3
"""scikit-learn's Isomap on exactly the frames bench_embed used.

    bench_embed --out DIR [...]          # writes DIR/embed_bench.json + arrays
    python3 bench/isomap_sklearn.py DIR  # fit/transform with sklearn, compare

For every training size: sklearn fit time and transform throughput on the
same training rows (our distinct rows) and queries, with the same k, d and
n_jobs = threads; the ratios ours/sklearn; and the Procrustes residual
between the two embeddings (orthogonal map + translation fitted on the
training embedding, applied to the queries too): |A R - B|_F / |B - mean B|_F.
Optional tool: needs python3-sklearn; never a test dependency.
"""
import json
import sys
import time

import numpy as np


def procrustes(a, b):
    """Orthogonal R, means so that (a - ma) R + mb ~ b."""
    ma, mb = a.mean(0), b.mean(0)
    u, _, vt = np.linalg.svd((a - ma).T @ (b - mb))
    return u @ vt, ma, mb


def residual(a, b, fit):
    r, ma, mb = fit
    return np.linalg.norm((a - ma) @ r + mb - b) / np.linalg.norm(b - b.mean(0))


def main(out_dir):
    from sklearn.manifold import Isomap
    import sklearn
    import threadpoolctl

    with open(f"{out_dir}/embed_bench.json") as f:
        cfg = json.load(f)
    k, d, threads = cfg["k"], cfg["dims"], cfg["threads"]
    print(f"isomap_sklearn: sklearn {sklearn.__version__}, numpy {np.__version__}, "
          f"source={cfg['source']} k={k} d={d} n_jobs={threads}")
    print(f"BLAS: {[(i['internal_api'], i.get('version')) for i in threadpoolctl.threadpool_info()]}")
    print("wall clock, then process CPU time (all threads; stabler on a loaded machine)")
    print("     n |  sk fit(s)  ours(s)  speedup | sk f/s   ours f/s  speedup |"
          " cpu: sk fit(s) ours(s) fit speedup  ext speedup | procrustes train  query")
    for run in cfg["runs"]:
        n, dims_in, m = run["rows"], run["dims_in"], run["queries"]
        p = run["prefix"]
        train = np.fromfile(f"{p}_train.f32", dtype=np.float32).reshape(n, dims_in)
        query = np.fromfile(f"{p}_query.f32", dtype=np.float32).reshape(m, dims_in)
        ours_train = np.fromfile(f"{p}_ours_train.f32", dtype=np.float32).reshape(n, d).astype(np.float64)
        ours_query = np.fromfile(f"{p}_ours_query.f32", dtype=np.float32).reshape(m, d).astype(np.float64)
        iso = Isomap(n_neighbors=k, n_components=d, path_method="D", neighbors_algorithm="brute",
                     n_jobs=threads)
        with threadpoolctl.threadpool_limits(threads):
            t0, c0 = time.perf_counter(), time.process_time()
            sk_train = iso.fit_transform(train).astype(np.float64)
            fit_s, fit_cpu = time.perf_counter() - t0, time.process_time() - c0
            t0, c0 = time.perf_counter(), time.process_time()
            sk_query = iso.transform(query).astype(np.float64)
            transform_s, transform_cpu = time.perf_counter() - t0, time.process_time() - c0
        fit = procrustes(ours_train, sk_train)
        print(f"{n:6d} | {fit_s:9.2f} {run['train_s']:8.2f} {fit_s / run['train_s']:7.1f}x | "
              f"{m / transform_s:7.0f} {m / run['extend_s']:9.0f} {transform_s / run['extend_s']:7.1f}x | "
              f"{fit_cpu:14.2f} {run['train_cpu']:7.2f} {fit_cpu / run['train_cpu']:11.1f}x "
              f"{transform_cpu / run['extend_cpu']:11.1f}x | "
              f"{residual(ours_train, sk_train, fit):16.2e} {residual(ours_query, sk_query, fit):6.2e}",
              flush=True)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
