// range_scan and knn_scan: the exact mode (see dri_query.h). No bounds, only
// early abandoning at the radius, so they are the oracle of every test.
#include <cmath>
#include <limits>

#include "engine/index/query_common.h"

namespace mocapdb::index {

Result<std::vector<Hit>> range_scan(const DriIndex& idx, double eps, const QueryDistance& dist,
                                    const QueryOptions& options, QueryStats* stats) {
  QueryTimer timer(stats);
  MOCAPDB_RETURN_IF_ERROR(validate_radius(eps));
  QueryStats st;
  st.clips = idx.rows.size();
  std::vector<Hit> hits;
  for (const ClipRow& row : idx.rows) {
    if (!eligible(options, row.clip)) continue;
    const double d = dist(row.clip, eps);
    ++st.distances_computed;
    if (std::isinf(d)) ++st.distances_abandoned;
    if (d <= eps) hits.push_back({row.clip, d, false, d});
  }
  sort_hits(hits);
  if (stats) *stats = st;
  return hits;
}

Result<std::vector<Hit>> knn_scan(const DriIndex& idx, size_t k, const QueryDistance& dist,
                                  const QueryOptions& options, QueryStats* stats) {
  QueryTimer timer(stats);
  QueryStats st;
  st.clips = idx.rows.size();
  MOCAPDB_RETURN_IF_ERROR(validate_hub_weight(options));
  std::vector<Hit> best;  // max-heap on (score, clip)
  double radius = std::numeric_limits<double>::infinity();  // on the score
  for (const ClipRow& row : idx.rows) {
    if (k == 0) break;
    if (!eligible(options, row.clip)) continue;
    const double off = options.hub_weight * hub_radius(idx, row);
    const double d = dist(row.clip, hub_abandon_at(radius, off, options.hub_weight));
    ++st.distances_computed;
    if (std::isinf(d)) ++st.distances_abandoned;
    const double score = hub_score(d, off, options.hub_weight);
    if (!(score <= radius)) continue;
    best.push_back({row.clip, d, false, score});
    std::push_heap(best.begin(), best.end(), hit_less);
    if (best.size() > k) {
      std::pop_heap(best.begin(), best.end(), hit_less);
      best.pop_back();
    }
    if (best.size() == k) radius = best.front().score;
  }
  sort_hits(best);
  if (stats) *stats = st;
  return best;
}

}  // namespace mocapdb::index
