// Synthetic databases for the index tests: clustered point clouds (like
// motion classes) with exact, early-abandoning oracles, and the brute-force
// answers every index query is compared with.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <unordered_map>
#include <vector>

#include "engine/index/dri.h"
#include "engine/index/dri_query.h"

namespace mocapdb::index::testing {

using Point = std::vector<double>;

enum class Metric { kEuclidean, kL1, kSquaredEuclidean /* not a metric */ };

// d(a, b) abandoned (+inf) as soon as a partial sum proves d > above. The
// full sum is computed in the same order either way, so the value never
// depends on `above`.
inline double point_distance(Metric metric, const Point& a, const Point& b, double above) {
  const bool root = metric == Metric::kEuclidean;
  // The squared limit is widened a hair: sqrt(sum) <= above must never be abandoned.
  const double limit = std::isinf(above) ? above : (root ? above * above * (1 + 1e-12) : above);
  double sum = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    const double diff = a[i] - b[i];
    sum += metric == Metric::kL1 ? std::fabs(diff) : diff * diff;
    if (sum > limit) return std::numeric_limits<double>::infinity();
  }
  return root ? std::sqrt(sum) : sum;
}

struct PointCloud {
  Metric metric = Metric::kEuclidean;
  std::unordered_map<ClipId, Point> points;
  std::vector<Point> centres;
  std::vector<double> spreads;
  std::vector<ClipId> ids;  // insertion order

  // Clip ids are sparse (not dense indices) on purpose.
  static ClipId id_of(size_t i) { return 1000 + 7 * static_cast<ClipId>(i); }

  PairDistance pair() const {
    return [this](ClipId a, ClipId b, double above) { return point_distance(metric, points.at(a), points.at(b), above); };
  }
  QueryDistance to(const Point& q) const {
    return [this, &q](ClipId c, double above) { return point_distance(metric, q, points.at(c), above); };
  }
  double exact(const Point& q, ClipId c) const { return point_distance(metric, q, points.at(c), INFINITY); }

  std::vector<float> ref_dist(const DriIndex& idx, const Point& q) const {
    std::vector<float> out;
    for (const Reference& r : idx.references) out.push_back(static_cast<float>(exact(q, r.clip)));
    return out;
  }
};

// `n` points in `clusters` Gaussian clusters of different spreads in [0,10]^dim.
// With `integer`, coordinates are rounded (many exact ties and duplicates).
inline PointCloud make_cloud(uint64_t seed, size_t n, size_t dim, size_t clusters, Metric metric,
                             bool integer = false) {
  PointCloud cloud;
  cloud.metric = metric;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uniform(0, 10), spread(0.2, 1.2);
  for (size_t c = 0; c < clusters; ++c) {
    Point centre(dim);
    for (double& x : centre) x = uniform(rng);
    cloud.centres.push_back(centre);
    cloud.spreads.push_back(spread(rng));
  }
  for (size_t i = 0; i < n; ++i) cloud.ids.push_back(PointCloud::id_of(i));
  std::shuffle(cloud.ids.begin(), cloud.ids.end(), rng);
  for (ClipId id : cloud.ids) {
    const size_t c = rng() % clusters;
    std::normal_distribution<double> noise(0, cloud.spreads[c]);
    Point p(dim);
    for (size_t k = 0; k < dim; ++k) p[k] = cloud.centres[c][k] + noise(rng);
    if (integer) {
      for (double& x : p) x = std::round(x);
    }
    cloud.points[id] = p;
  }
  return cloud;
}

// A query drawn like the data (usually not in the database).
inline Point make_query(const PointCloud& cloud, std::mt19937_64& rng, bool integer = false) {
  const size_t c = rng() % cloud.centres.size();
  std::normal_distribution<double> noise(0, cloud.spreads[c]);
  Point q = cloud.centres[c];
  for (double& x : q) x += noise(rng);
  if (integer) {
    for (double& x : q) x = std::round(x);
  }
  return q;
}

// Every indexed clip with its exact distance, in (distance, id) order.
inline std::vector<Hit> brute_force(const PointCloud& cloud, const DriIndex& idx, const Point& q,
                                    const QueryOptions& options = {}) {
  std::vector<Hit> all;
  for (const ClipRow& row : idx.rows) {
    if (row.clip == options.exclude || (options.filter && !options.filter(row.clip))) continue;
    const double d = cloud.exact(q, row.clip);
    all.push_back({row.clip, d, false, hub_score(d, options.hub_weight * hub_radius(idx, row), options.hub_weight)});
  }
  // By score (= distance without hub reduction), ties by clip.
  std::sort(all.begin(), all.end(), [](const Hit& a, const Hit& b) {
    return a.score != b.score ? a.score < b.score : a.clip < b.clip;
  });
  return all;
}

inline std::vector<Hit> brute_knn(std::vector<Hit> all, size_t k) {
  if (all.size() > k) all.resize(k);
  return all;
}

inline std::vector<Hit> brute_range(const std::vector<Hit>& all, double eps) {
  std::vector<Hit> out;
  for (const Hit& h : all) {
    if (h.distance <= eps) out.push_back(h);
  }
  return out;
}

// Fraction of `truth` ids found in `got` (1 when truth is empty).
inline double recall(const std::vector<Hit>& truth, const std::vector<Hit>& got) {
  if (truth.empty()) return 1;
  size_t found = 0;
  for (const Hit& t : truth) {
    found += std::any_of(got.begin(), got.end(), [&](const Hit& g) { return g.clip == t.clip; });
  }
  return static_cast<double>(found) / static_cast<double>(truth.size());
}

}  // namespace mocapdb::index::testing
