// bench_index: the double-reference index against its baselines in one run
// (db_bench style: configuration and seed first, then one line per method).
//
//   bench_index [--sizes 1000,5000,50000] [--queries Q] [--k K] [--seed S]
//               [--refs M] [--per-clip M_s] [--omega W] [--kinds erp,dtw] [--target R]
//               [--workloads structured,noisy]
//
// Workload: clustered sequences like motion classes (30 prototype random
// walks in d = 8, members are time-warped noisy copies of 15-35 frames) and
// held-out queries drawn the same way. Distances are the real kernels of
// engine/distance: ERP (a metric: the index must be exact) and DTW (not a
// metric: the index runs with the slack calibrated for the target recall).
// For k-NN(k) and for a range query returning ~k clips, per method: distance
// kernel runs per query (% of N; for the indexes including the M reference
// distances, and, like the exact scan, not counting candidates the cheap
// distance lower bound rejects), p50/p95 latency, recall against the exact scan. Then the build time and the cost
// of one insert. One thread throughout.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "engine/distance/cascade.h"
#include "engine/distance/distance.h"
#include "engine/distance/scan.h"
#include "engine/distance/sequence_set.h"
#include "engine/index/dri.h"
#include "engine/index/dri_query.h"
#include "engine/index/slack_calibration.h"

namespace mocapdb {
namespace {

using distance::DistanceKind;
using distance::DistanceParams;
using distance::SeqView;
using distance::SequenceSet;
using distance::Workspace;
using index::ClipId;
using index::Hit;

constexpr uint32_t kDims = 8;

struct Config {
  std::vector<size_t> sizes{1000, 5000, 50000};
  std::vector<DistanceKind> kinds{DistanceKind::kErp, DistanceKind::kDtw};
  size_t queries = 40, k = 10;
  uint64_t seed = 20261213;
  index::DriParams dri;
  double target = 0.99;
  std::vector<bool> structured{true, false};
};

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

struct Seq {
  std::vector<float> data;
  uint32_t frames = 0;
  SeqView view() const { return SeqView{data.data(), frames, kDims}; }
};

Seq random_walk(std::mt19937_64& rng, uint32_t frames) {
  std::normal_distribution<double> step(0.0, 0.3), start(0.0, 1.0);
  Seq s{std::vector<float>(static_cast<size_t>(frames) * kDims), frames};
  for (uint32_t c = 0; c < kDims; ++c) {
    double x = start(rng);
    for (uint32_t t = 0; t < frames; ++t) s.data[t * kDims + c] = static_cast<float>(x += step(rng));
  }
  return s;
}

// A class member: the prototype under a random smooth time warp, plus noise.
// "structured" members also vary along a few continuous factors, as
// performances of one motion by different actors do (amplitude, a posture
// offset) with less frame noise; "noisy" members are noise balls (hardest for
// any pivot index: all in-class distances concentrate).
Seq warped_copy(std::mt19937_64& rng, const Seq& proto, uint32_t frames, bool structured) {
  std::uniform_real_distribution<double> bend(-0.15, 0.15), amplitude(0.75, 1.25);
  std::normal_distribution<double> noise(0.0, structured ? 0.03 : 0.08), offset(0.0, 0.4);
  const double a = bend(rng);
  const double gain = structured ? amplitude(rng) : 1.0;
  double shift[kDims] = {};
  if (structured) {
    for (double& x : shift) x = offset(rng);
  }
  Seq s{std::vector<float>(static_cast<size_t>(frames) * kDims), frames};
  for (uint32_t t = 0; t < frames; ++t) {
    const double u = frames > 1 ? double(t) / (frames - 1) : 0.0;
    const double w = std::clamp(u + a * u * (1 - u) * 4, 0.0, 1.0) * (proto.frames - 1);
    const uint32_t i0 = static_cast<uint32_t>(w), i1 = std::min(i0 + 1, proto.frames - 1);
    const double f = w - i0;
    for (uint32_t c = 0; c < kDims; ++c) {
      const double v = proto.data[i0 * kDims + c] * (1 - f) + proto.data[i1 * kDims + c] * f;
      s.data[t * kDims + c] = static_cast<float>(gain * v + shift[c] + noise(rng));
    }
  }
  return s;
}

struct Workload {
  SequenceSet set{kDims};  // clip id == position
  std::vector<Seq> queries, inserts;
};

Workload make_workload(uint64_t seed, size_t n, size_t queries, bool structured, const DistanceParams& params) {
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<uint32_t> len(15, 35);
  std::vector<Seq> protos;
  for (int c = 0; c < 30; ++c) protos.push_back(random_walk(rng, 30));
  Workload w;
  w.set.reserve(n, n * 25);
  for (size_t i = 0; i < n; ++i) {
    const Seq s = warped_copy(rng, protos[rng() % protos.size()], len(rng), structured);
    w.set.add(i, s.view(), distance::summarize(s.view(), params));
  }
  for (size_t i = 0; i < queries; ++i) w.queries.push_back(warped_copy(rng, protos[rng() % protos.size()], len(rng), structured));
  for (size_t i = 0; i < 50; ++i) w.inserts.push_back(warped_copy(rng, protos[rng() % protos.size()], len(rng), structured));
  return w;
}

struct Measure {
  std::vector<double> seconds;
  double distances = 0, by_sets = 0, recall = 0;
  void add(double s, uint64_t d, uint64_t sets, double r) {
    seconds.push_back(s), distances += static_cast<double>(d), by_sets += static_cast<double>(sets), recall += r;
  }
};

double percentile(std::vector<double> v, double p) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size())))];
}

double recall_of(const std::vector<Hit>& truth, const std::vector<Hit>& got) {
  if (truth.empty()) return 1;
  size_t found = 0;
  for (const Hit& t : truth) {
    found += std::any_of(got.begin(), got.end(), [&](const Hit& g) { return g.clip == t.clip; });
  }
  return static_cast<double>(found) / static_cast<double>(truth.size());
}

void print(const char* what, const char* method, const Measure& m, size_t n, double baseline_p50) {
  const double q = static_cast<double>(m.seconds.size());
  const double p50 = percentile(m.seconds, 0.5);
  std::printf("  %-6s %-14s dist/query %9.1f (%6.2f%% of N)  sets %6.1f%%  p50 %8.3f ms  p95 %8.3f ms  "
              "speedup x%6.2f  recall %.4f\n",
              what, method, m.distances / q, 100 * m.distances / q / static_cast<double>(n),
              100 * m.by_sets / q / static_cast<double>(n), p50 * 1e3, percentile(m.seconds, 0.95) * 1e3,
              baseline_p50 / p50, m.recall / q);
}

// Query-side distance: the exact scan's cascade (bounds, then the kernel;
// `kernels` counts the kernel runs, which is what the exact scan's
// distances_computed counts too).
struct QueryOracle {
  QueryOracle(const SequenceSet& set_, const DistanceParams& params_, SeqView q_, Workspace& ws_, uint64_t* kernels_)
      : set(set_), params(params_), q(q_), ws(ws_), kernels(kernels_),
        cascade(set_, q_, params_, distance::BoundCascade::kKimKeogh) {}
  const SequenceSet& set;
  const DistanceParams& params;
  SeqView q;
  Workspace& ws;
  uint64_t* kernels;
  distance::Cascade cascade;
  double operator()(ClipId c, double above) const {
    distance::CascadeCounters counters;
    const double d = cascade.evaluate(static_cast<size_t>(c), above, ws, counters);
    *kernels += counters.computed;
    return d;
  }
};

std::vector<float> reference_distances(const index::DriIndex& idx, const QueryOracle& oracle) {
  std::vector<float> qd;
  for (const index::Reference& r : idx.references) qd.push_back(static_cast<float>(oracle(r.clip, distance::kInfinity)));
  return qd;
}

std::vector<Hit> to_hits(const std::vector<distance::ScanHit>& hits) {
  std::vector<Hit> out;
  for (const auto& h : hits) out.push_back({h.id, h.distance, false});
  return out;
}

void run_size_kind(const Config& cfg, size_t n, DistanceKind kind, bool structured) {
  DistanceParams params;
  params.kind = kind;
  const Workload w = make_workload(cfg.seed + n, n, cfg.queries, structured, params);
  Workspace ws;
  index::PairDistance pair = [&](ClipId a, ClipId b, double above) {
    return distance::compute(w.set.view(a), w.set.view(b), params, above, ws);
  };
  std::vector<ClipId> ids(n);
  for (size_t i = 0; i < n; ++i) ids[i] = i;
  double t0 = now();
  auto built = index::build_dri(ids, pair, cfg.dri);
  const double build_s = now() - t0;
  if (!built.ok()) {
    std::printf("build failed: %s\n", built.status().ToString().c_str());
    return;
  }
  index::DriIndex& idx = built.value();
  double slack = 0, cal_s = 0;
  if (!distance::is_metric(kind)) {
    t0 = now();
    auto cal = index::calibrate_slack(idx, pair, cfg.target);
    cal_s = now() - t0;
    if (cal.ok()) slack = cal->slack;
    std::printf("  slack calibration: slack %.4g (scale %.4g), sample recall at slack 0: %.3f, %.1f s\n", slack,
                idx.scale, cal.ok() ? cal->recall_at_zero : 0.0, cal_s);
  }
  double avg_far = 0, avg_near = 0;
  for (size_t j = 0; j < idx.references.size(); ++j) avg_far += idx.far[j].size(), avg_near += idx.near[j].size();
  std::printf("N=%zu %s %s: build %.2f s, M=%zu refs, scale %.4g, avg |FAR| %.0f |NEAR| %.0f\n", n,
              std::string(distance::distance_name(kind)).c_str(), structured ? "structured" : "noisy", build_s, idx.references.size(), idx.scale,
              avg_far / idx.references.size(), avg_near / idx.references.size());

  Measure naive, scan, one_way, dri, r_scan, r_one_way, r_dri;
  distance::ScanOptions scan_options;
  scan_options.threads = 1;
  // One global range: the median over the queries of the k-th NN distance.
  std::vector<double> kth;
  std::vector<std::vector<Hit>> truth_knn;
  for (const Seq& q : w.queries) {
    distance::ScanStats st;
    t0 = now();
    truth_knn.push_back(to_hits(distance::knn_scan(w.set, q.view(), cfg.k, params, scan_options, &st)));
    scan.add(now() - t0, st.distances_computed, 0, 1);
    kth.push_back(truth_knn.back().back().distance);
  }
  const double eps = percentile(kth, 0.5);
  index::QueryOptions qopt;
  qopt.slack = slack;
  for (size_t t = 0; t < w.queries.size(); ++t) {
    uint64_t kernels = 0;
    const QueryOracle oracle(w.set, params, w.queries[t].view(), ws, &kernels);
    t0 = now();  // naive: every distance in full
    double best = 0;
    for (size_t i = 0; i < n; ++i) best += distance::compute(oracle.q, w.set.view(i), params, distance::kInfinity, ws);
    naive.add(now() - t0, n, 0, best > 0 ? 1 : 0);
    index::QueryStats st;
    kernels = 0;
    t0 = now();
    std::vector<float> qd = reference_distances(idx, oracle);
    auto hits = index::knn_query_one_way(idx, qd, cfg.k, oracle, qopt, &st);
    one_way.add(now() - t0, kernels, 0, recall_of(truth_knn[t], *hits));
    kernels = 0;
    t0 = now();
    qd = reference_distances(idx, oracle);
    hits = index::knn_query(idx, qd, cfg.k, oracle, qopt, &st);
    dri.add(now() - t0, kernels, st.dropped_by_sets, recall_of(truth_knn[t], *hits));

    distance::ScanStats sst;
    t0 = now();
    const auto truth_range = to_hits(distance::range_scan(w.set, oracle.q, eps, params, scan_options, &sst));
    r_scan.add(now() - t0, sst.distances_computed, 0, 1);
    kernels = 0;
    t0 = now();
    qd = reference_distances(idx, oracle);
    hits = index::range_query_one_way(idx, qd, eps, oracle, qopt, &st);
    r_one_way.add(now() - t0, kernels, 0, recall_of(truth_range, *hits));
    kernels = 0;
    t0 = now();
    qd = reference_distances(idx, oracle);
    hits = index::range_query(idx, qd, eps, oracle, qopt, &st);
    r_dri.add(now() - t0, kernels, st.dropped_by_sets, recall_of(truth_range, *hits));
  }
  const double base = percentile(naive.seconds, 0.5);
  print("knn", "naive scan", naive, n, base);
  print("knn", "exact scan", scan, n, base);
  print("knn", "one-way refs", one_way, n, base);
  print("knn", "DRI", dri, n, base);
  std::printf("  range eps=%.4g (median k-th NN distance)\n", eps);
  print("range", "exact scan", r_scan, n, base);
  print("range", "one-way refs", r_one_way, n, base);
  print("range", "DRI", r_dri, n, base);
  std::printf("  DRI vs exact scan: knn x%.2f, range x%.2f; DRI vs one-way: knn x%.2f, range x%.2f (p50)\n",
              percentile(scan.seconds, 0.5) / percentile(dri.seconds, 0.5),
              percentile(r_scan.seconds, 0.5) / percentile(r_dri.seconds, 0.5),
              percentile(one_way.seconds, 0.5) / percentile(dri.seconds, 0.5),
              percentile(r_one_way.seconds, 0.5) / percentile(r_dri.seconds, 0.5));

  // One insert: M reference distances + M_s + FAR/NEAR (no storage).
  t0 = now();
  for (size_t i = 0; i < w.inserts.size(); ++i) {
    const Seq& s = w.inserts[i];
    std::vector<float> rd;
    for (const index::Reference& r : idx.references) {
      rd.push_back(static_cast<float>(distance::compute(w.set.view(r.clip), s.view(), params, distance::kInfinity, ws)));
    }
    auto row = index::make_row(idx, n + i, std::move(rd));
    if (!row.ok() || !index::insert(idx, std::move(row.value())).ok()) std::printf("insert failed\n");
  }
  std::printf("  insert: %.3f ms per clip (M distances + M_s + sets)\n\n", (now() - t0) * 1e3 / w.inserts.size());
}

std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> out;
  size_t start = 0;
  while (start <= s.size()) {
    const size_t comma = s.find(',', start);
    out.push_back(s.substr(start, comma == std::string::npos ? std::string::npos : comma - start));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

bool parse(int argc, char** argv, Config& cfg) {
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string flag = argv[i], value = argv[i + 1];
    if (flag == "--sizes") {
      cfg.sizes.clear();
      for (const auto& s : split(value)) cfg.sizes.push_back(std::strtoull(s.c_str(), nullptr, 10));
    } else if (flag == "--kinds") {
      cfg.kinds.clear();
      for (const auto& s : split(value)) {
        auto kind = distance::parse_distance_name(s);
        if (!kind.ok()) return false;
        cfg.kinds.push_back(*kind);
      }
    } else if (flag == "--workloads") {
      cfg.structured.clear();
      for (const auto& s : split(value)) {
        if (s != "structured" && s != "noisy") return false;
        cfg.structured.push_back(s == "structured");
      }
    } else if (flag == "--queries") cfg.queries = std::strtoull(value.c_str(), nullptr, 10);
    else if (flag == "--k") cfg.k = std::strtoull(value.c_str(), nullptr, 10);
    else if (flag == "--seed") cfg.seed = std::strtoull(value.c_str(), nullptr, 10);
    else if (flag == "--refs") cfg.dri.references = static_cast<uint32_t>(std::strtoul(value.c_str(), nullptr, 10));
    else if (flag == "--per-clip") cfg.dri.per_clip_refs = static_cast<uint32_t>(std::strtoul(value.c_str(), nullptr, 10));
    else if (flag == "--omega") cfg.dri.omega = std::strtod(value.c_str(), nullptr);
    else if (flag == "--benefit-eps") cfg.dri.benefit_eps = std::strtod(value.c_str(), nullptr);
    else if (flag == "--target") cfg.target = std::strtod(value.c_str(), nullptr);
    else return false;
  }
  return argc % 2 == 1 && cfg.queries > 0 && cfg.k > 0;
}

}  // namespace
}  // namespace mocapdb

int main(int argc, char** argv) {
  mocapdb::Config cfg;
  if (!mocapdb::parse(argc, argv, cfg)) {
    std::fprintf(stderr, "usage: bench_index [--sizes 1000,5000,50000] [--kinds erp,dtw] [--queries Q] [--k K] "
                         "[--seed S] [--refs M] [--per-clip M_s] [--omega W] [--benefit-eps E] [--target R] "
                         "[--workloads structured,noisy]\n");
    return 2;
  }
  std::printf("bench_index: seed %llu, queries %zu, k %zu, M %u, m_s %u, omega %.3g, benefit_eps %.3g, |S'| %u, "
              "|Q| %u, recall target (DTW) %.3f, one thread\n\n",
              static_cast<unsigned long long>(cfg.seed), cfg.queries, cfg.k, cfg.dri.references, cfg.dri.per_clip_refs,
              cfg.dri.omega, cfg.dri.benefit_eps, cfg.dri.cluster_sample, cfg.dri.sample_queries, cfg.target);
  for (size_t n : cfg.sizes) {
    for (bool structured : cfg.structured) {
      for (auto kind : cfg.kinds) mocapdb::run_size_kind(cfg, n, kind, structured);
    }
  }
  return 0;
}
