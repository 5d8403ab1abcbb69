// range_query and range_query_one_way (see dri_query.h).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <vector>

#include "engine/index/bounds.h"
#include "engine/index/query_common.h"
#include "engine/index/set_pruning.h"

namespace mocapdb::index {

namespace {

enum class Mode { kDoubleReference, kOneWay };

// What one part of the bounds pass decided (steps 3-4 before any distance).
struct PartDecisions {
  std::vector<Hit> accepted;       // by the upper bound, distance not computed
  std::vector<ClipId> pending;     // distance to compute
  std::vector<uint8_t> pending_ub; // pending[i] was also accepted by the upper bound
  uint64_t dropped_by_lower_bound = 0, accepted_by_upper_bound = 0;

  void clear() {
    accepted.clear();
    pending.clear();
    pending_ub.clear();
    dropped_by_lower_bound = accepted_by_upper_bound = 0;
  }
};

// Steps 3-4 for one clip that survived the sets.
void decide_clip(size_t row, ClipId clip, const Bounds& b, double eps, const QueryOptions& options,
                 PartDecisions& out) {
  if (b.lb > eps) {
    ++out.dropped_by_lower_bound;
    return;
  }
  if (!eligible(options, clip)) return;
  const bool by_upper_bound = b.ub <= eps;
  // The row bound is exact (no slack): it also drops an upper-bound hit whose
  // distance is to be computed anyway, which a slack-relaxed UB let in.
  const bool computed = !by_upper_bound || options.exact_distance_for_upper_bound_hits;
  if (computed && options.row_lower_bound && options.row_lower_bound(row) > eps) {
    ++out.dropped_by_lower_bound;
    return;
  }
  if (by_upper_bound) {
    ++out.accepted_by_upper_bound;
    if (!options.exact_distance_for_upper_bound_hits) {
      out.accepted.push_back({clip, b.ub, true, b.ub});
      return;
    }
  }
  out.pending.push_back(clip);
  out.pending_ub.push_back(by_upper_bound ? 1 : 0);
}

// Two phases: the bounds over all M references decide every row the sets
// left (a block of rows at a time from the column copy, vectorised; in parts
// through options.parallel_for on a large index), then the pending distances
// run, all at once through distance_batch (the radius is fixed: nothing to
// gain from an order) or in turn. The answers and counts do not depend on
// how either phase is spread over cores.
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
  RefColumns owned;
  Result<const RefColumns*> got = columns_for(idx, options, &owned);
  if (!got.ok()) return got.status();
  const RefColumns& cols = **got;
  constexpr size_t kB = RefColumns::kBlock;
  const size_t n = cols.rows, blocks = (n + kB - 1) / kB;
  std::vector<PartDecisions> parts((blocks + kBoundPartBlocks - 1) / kBoundPartBlocks);
  for_parts(options, n, blocks, kBoundPartBlocks, [&](size_t part, size_t block_begin, size_t block_end) {
    PartDecisions& out = parts[part];
    out.clear();
    float lb[kB], ub[kB];
    for (size_t first = block_begin * kB; first < std::min(n, block_end * kB); first += kB) {
      const uint64_t gone = sets ? sets->dropped_word(first / kB) : 0;
      const size_t count = std::min(kB, n - first);
      if (gone == (count == kB ? ~uint64_t{0} : (uint64_t{1} << count) - 1)) continue;
      bounds_block(cols, qd.data(), first, *slack, lb, ub);
      for (size_t b = 0; b < count; ++b)
        if (!((gone >> b) & 1)) decide_clip(first + b, cols.ids[first + b], {lb[b], ub[b]}, eps, options, out);
    }
  });
  std::vector<Hit> hits;
  std::vector<ClipId> pending;
  std::vector<uint8_t> pending_ub;
  for (const PartDecisions& p : parts) {
    st.dropped_by_lower_bound += p.dropped_by_lower_bound;
    st.accepted_by_upper_bound += p.accepted_by_upper_bound;
    hits.insert(hits.end(), p.accepted.begin(), p.accepted.end());
    pending.insert(pending.end(), p.pending.begin(), p.pending.end());
    pending_ub.insert(pending_ub.end(), p.pending_ub.begin(), p.pending_ub.end());
  }
  std::vector<double> d(pending.size(), std::numeric_limits<double>::infinity());
  if (options.distance_batch && pending.size() > 1) {
    options.distance_batch(pending, eps, d);
  } else {
    for (size_t i = 0; i < pending.size(); ++i) d[i] = dist(pending[i], eps);
  }
  for (size_t i = 0; i < pending.size(); ++i) {
    ++st.distances_computed;
    if (std::isinf(d[i])) ++st.distances_abandoned;
    if (d[i] <= eps) hits.push_back({pending[i], d[i], pending_ub[i] != 0, d[i]});
  }
  sort_hits(hits);
  const AnswerCheck check = check_answers(idx, cols, qd, options, 0, eps, hits);
  st.references_missed = check.references_missed;
  st.answer_slack_needed = check.slack_needed;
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
