// range_query and range_query_one_way (see dri_query.h).
#include <cmath>
#include <optional>

#include "engine/index/bounds.h"
#include "engine/index/query_common.h"
#include "engine/index/set_pruning.h"

namespace mocapdb::index {

namespace {

enum class Mode { kDoubleReference, kOneWay };

// Steps 3-4 for one clip that survived the sets.
void decide_clip(const ClipRow& row, const Bounds& b, double eps, const QueryDistance& dist,
                 const QueryOptions& options, QueryStats& st, std::vector<Hit>& hits) {
  if (b.lb > eps) {
    ++st.dropped_by_lower_bound;
    return;
  }
  if (!eligible(options, row.clip)) return;
  const bool by_upper_bound = b.ub <= eps;
  if (by_upper_bound) {
    ++st.accepted_by_upper_bound;
    if (!options.exact_distance_for_upper_bound_hits) {
      hits.push_back({row.clip, b.ub, true});
      return;
    }
  }
  const double d = dist(row.clip, eps);
  ++st.distances_computed;
  if (std::isinf(d)) ++st.distances_abandoned;
  if (d <= eps) hits.push_back({row.clip, d, by_upper_bound});
}

Result<std::vector<Hit>> range_impl(Mode mode, const DriIndex& idx, std::span<const float> qd, double eps,
                                    const QueryDistance& dist, const QueryOptions& options, QueryStats* stats) {
  QueryTimer timer(stats);
  MOCAPDB_RETURN_IF_ERROR(validate_query(idx, qd));
  MOCAPDB_RETURN_IF_ERROR(validate_radius(eps));
  Result<double> slack = effective_slack(idx, options);
  if (!slack.ok()) return slack.status();
  QueryStats st;
  st.clips = idx.rows.size();
  st.reference_distances = qd.size();
  std::optional<SetPruner> sets;
  if (mode == Mode::kDoubleReference) {
    sets.emplace(idx, qd, *slack);
    st.dropped_by_sets = sets->apply(eps);
  }
  std::vector<Hit> hits;
  const size_t m = idx.references.size();
  for (size_t i = 0; i < idx.rows.size(); ++i) {
    if (sets && sets->dropped(i)) continue;
    const ClipRow& row = idx.rows[i];
    Bounds b = mode == Mode::kDoubleReference
                   ? bounds_over_list(qd.data(), row.ref_dist.data(), row.ref_list.data(), row.ref_list.size(), *slack)
                   : bounds_over_all(qd.data(), row.ref_dist.data(), m, *slack);
    // The clip's own M_s first (cheap); only when it cannot decide, every
    // stored reference distance (as tight as the one-way index, at its cost).
    const bool undecided = b.lb <= eps && b.ub > eps;
    if (mode == Mode::kDoubleReference && undecided) b = bounds_over_all(qd.data(), row.ref_dist.data(), m, *slack);
    decide_clip(row, b, eps, dist, options, st, hits);
  }
  sort_hits(hits);
  if (stats) *stats = st;
  return hits;
}

}  // namespace

Result<std::vector<Hit>> range_query(const DriIndex& idx, std::span<const float> query_ref_dist, double eps,
                                     const QueryDistance& dist, const QueryOptions& options, QueryStats* stats) {
  return range_impl(Mode::kDoubleReference, idx, query_ref_dist, eps, dist, options, stats);
}

Result<std::vector<Hit>> range_query_one_way(const DriIndex& idx, std::span<const float> query_ref_dist, double eps,
                                             const QueryDistance& dist, const QueryOptions& options,
                                             QueryStats* stats) {
  return range_impl(Mode::kOneWay, idx, query_ref_dist, eps, dist, options, stats);
}

}  // namespace mocapdb::index
