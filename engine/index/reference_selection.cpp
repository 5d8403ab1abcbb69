#include "engine/index/reference_selection.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <string>

namespace mocapdb::index {

double CheckedOracle::operator()(ClipId a, ClipId b) {
  ++calls_;
  double d = dist_(a, b, std::numeric_limits<double>::infinity());
  if (std::isfinite(d) && d >= 0) return d;
  if (status_.ok()) {
    status_ = Status::InvalidArgument("distance oracle returned " + std::to_string(d) + " for clips " +
                                      std::to_string(a) + " and " + std::to_string(b) +
                                      " (must be finite and >= 0 when not abandoned)");
  }
  return 0;
}

namespace {

using Rng = std::mt19937_64;

size_t pick(Rng& rng, size_t n) { return static_cast<size_t>(rng() % n); }

// k distinct indices of [0, n) in random order (partial Fisher-Yates).
std::vector<size_t> sample_indices(Rng& rng, size_t n, size_t k) {
  std::vector<size_t> all(n);
  std::iota(all.begin(), all.end(), size_t{0});
  k = std::min(k, n);
  for (size_t i = 0; i < k; ++i) std::swap(all[i], all[i + pick(rng, n - i)]);
  all.resize(k);
  return all;
}

// Farthest-first seeds over `pool` (indices into clips) and nearest-seed
// assignment. Returns, per cluster, its members (indices into clips); the
// seed is each cluster's first member.
std::vector<std::vector<size_t>> cluster_pool(std::span<const ClipId> clips, const std::vector<size_t>& pool,
                                              size_t clusters, CheckedOracle& dist, Rng& rng) {
  const size_t n = pool.size();
  std::vector<double> nearest(n, std::numeric_limits<double>::infinity());
  std::vector<uint32_t> owner(n, 0);
  std::vector<size_t> seeds;
  size_t next = pick(rng, n);
  for (size_t c = 0; c < clusters; ++c) {
    const size_t seed = next;
    seeds.push_back(seed);
    nearest[seed] = 0;
    owner[seed] = static_cast<uint32_t>(c);
    double farthest = -1;
    for (size_t p = 0; p < n; ++p) {
      if (p != seed && nearest[p] > 0) {
        double d = dist(clips[pool[seed]], clips[pool[p]]);
        if (d < nearest[p]) nearest[p] = d, owner[p] = static_cast<uint32_t>(c);
      }
      if (nearest[p] > farthest) farthest = nearest[p], next = p;
    }
    if (farthest <= 0) break;  // every pool clip coincides with a seed
  }
  std::vector<std::vector<size_t>> members(seeds.size());
  for (size_t c = 0; c < seeds.size(); ++c) members[c].push_back(pool[seeds[c]]);
  for (size_t p = 0; p < n; ++p) {
    if (pool[p] != members[owner[p]].front()) members[owner[p]].push_back(pool[p]);
  }
  return members;
}

// Approximate medoid: the candidate (seed + up to 7 random members) with the
// smallest distance sum to up to 32 random members. Exact medoids would cost
// O(cluster^2) oracle calls, i.e. O(N^2 / |S'|) over the build.
size_t approximate_medoid(std::span<const ClipId> clips, const std::vector<size_t>& members,
                          CheckedOracle& dist, Rng& rng) {
  if (members.size() <= 2) return members.front();
  std::vector<size_t> candidates = sample_indices(rng, members.size(), 8);
  if (std::find(candidates.begin(), candidates.end(), size_t{0}) == candidates.end()) candidates[0] = 0;
  const std::vector<size_t> probes = sample_indices(rng, members.size(), 32);
  size_t best = members.front();
  double best_sum = std::numeric_limits<double>::infinity();
  for (size_t c : candidates) {
    double sum = 0;
    for (size_t p : probes) {
      if (p != c) sum += dist(clips[members[c]], clips[members[p]]);
    }
    if (sum < best_sum) best_sum = sum, best = members[c];
  }
  return best;
}

// Median of the values (destroys their order). 0 for none.
double median(std::vector<float>& values) {
  if (values.empty()) return 0;
  auto mid = values.begin() + static_cast<std::ptrdiff_t>(values.size() / 2);
  std::nth_element(values.begin(), mid, values.end());
  return *mid;
}

// Selects references in decreasing variance order with ω-exclusion (§3.1 step 3).
void select_by_variance(std::span<const ClipId> clips, const std::vector<double>& variance,
                        const std::vector<double>& mean, size_t wanted, CheckedOracle& dist,
                        ReferenceChoice& out) {
  const size_t n = clips.size();
  std::vector<size_t> order(n);
  std::iota(order.begin(), order.end(), size_t{0});
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return variance[a] > variance[b]; });
  std::vector<char> alive(n, 1);
  for (size_t pos : order) {
    if (out.positions.size() == wanted) break;
    if (!alive[pos]) continue;
    std::vector<float> column(n);
    double farthest = 0;
    for (size_t i = 0; i < n; ++i) {
      column[i] = static_cast<float>(dist(clips[pos], clips[i]));
      farthest = std::max(farthest, static_cast<double>(column[i]));
    }
    for (size_t i = 0; i < n; ++i) {
      if (column[i] <= out.omega || column[i] >= farthest - out.omega) alive[i] = 0;
    }
    alive[pos] = 0;
    out.positions.push_back(pos);
    out.mu.push_back(mean[pos]);
    out.farthest.push_back(farthest);
    out.columns.push_back(std::move(column));
  }
}

}  // namespace

Result<ReferenceChoice> choose_references(std::span<const ClipId> clips, CheckedOracle& dist,
                                          const DriParams& params) {
  Rng rng(params.seed);
  const size_t n = clips.size();
  ReferenceChoice out;
  const std::vector<size_t> pool = sample_indices(rng, n, std::max<size_t>(params.cluster_pool, 1));
  auto clusters = cluster_pool(clips, pool, std::min<size_t>(params.cluster_sample, pool.size()), dist, rng);
  for (const auto& members : clusters) out.medoids.push_back(approximate_medoid(clips, members, dist, rng));
  MOCAPDB_RETURN_IF_ERROR(dist.status());

  std::vector<double> mean(n), variance(n);
  std::vector<float> all_distances;
  all_distances.reserve(n * out.medoids.size());
  for (size_t i = 0; i < n; ++i) {
    double sum = 0, sum_sq = 0;
    for (size_t m : out.medoids) {
      double d = dist(clips[i], clips[m]);
      sum += d, sum_sq += d * d;
      all_distances.push_back(static_cast<float>(d));
    }
    const double k = static_cast<double>(out.medoids.size());
    mean[i] = sum / k;
    variance[i] = std::max(0.0, sum_sq / k - mean[i] * mean[i]);
  }
  MOCAPDB_RETURN_IF_ERROR(dist.status());
  out.scale = median(all_distances);
  if (!(out.scale > 0)) out.scale = 1;  // all sampled distances zero: any positive unit will do
  out.omega = params.omega * out.scale;
  select_by_variance(clips, variance, mean, std::min<size_t>(params.references, n), dist, out);
  MOCAPDB_RETURN_IF_ERROR(dist.status());
  return out;
}

}  // namespace mocapdb::index
