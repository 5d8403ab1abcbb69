// range_query and range_query_one_way (see dri_query.h).
#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>

#include "engine/index/bounds.h"
#include "engine/index/query_common.h"
#include "engine/index/set_pruning.h"

namespace mocapdb::index {

namespace {

enum class Mode { kDoubleReference, kOneWay };

// Step 4's distances: pending clips whose bounds did not decide them,
// computed in turn or, with distance_batch, kRound at a time.
class PendingDistances {
 public:
  PendingDistances(double eps, const QueryDistance& dist, const QueryOptions& options, QueryStats& st,
                   std::vector<Hit>& hits)
      : eps_(eps), dist_(dist), options_(options), st_(st), hits_(hits) {}

  void add(ClipId clip, bool by_upper_bound) {
    if (!options_.distance_batch) {
      finish(clip, by_upper_bound, dist_(clip, eps_));
      return;
    }
    clips_.push_back(clip);
    by_ub_.push_back(by_upper_bound);
    if (clips_.size() == QueryOptions::kRound) flush();
  }

  void flush() {
    if (clips_.empty()) return;
    out_.assign(clips_.size(), std::numeric_limits<double>::infinity());
    options_.distance_batch(clips_, eps_, out_);
    for (size_t i = 0; i < clips_.size(); ++i) finish(clips_[i], by_ub_[i], out_[i]);
    clips_.clear();
    by_ub_.clear();
  }

 private:
  void finish(ClipId clip, bool by_upper_bound, double d) {
    ++st_.distances_computed;
    if (std::isinf(d)) ++st_.distances_abandoned;
    if (d <= eps_) hits_.push_back({clip, d, by_upper_bound, d});
  }

  double eps_;
  const QueryDistance& dist_;
  const QueryOptions& options_;
  QueryStats& st_;
  std::vector<Hit>& hits_;
  std::vector<ClipId> clips_;
  std::vector<bool> by_ub_;
  std::vector<double> out_;
};

// Steps 3-4 for one clip that survived the sets.
void decide_clip(size_t row, ClipId clip, const Bounds& b, double eps, const QueryOptions& options,
                 QueryStats& st, std::vector<Hit>& hits, PendingDistances& pending) {
  if (b.lb > eps) {
    ++st.dropped_by_lower_bound;
    return;
  }
  if (!eligible(options, clip)) return;
  const bool by_upper_bound = b.ub <= eps;
  // The row bound is exact (no slack): it also drops an upper-bound hit whose
  // distance is to be computed anyway, which a slack-relaxed UB let in.
  const bool computed = !by_upper_bound || options.exact_distance_for_upper_bound_hits;
  if (computed && options.row_lower_bound && options.row_lower_bound(row) > eps) {
    ++st.dropped_by_lower_bound;
    return;
  }
  if (by_upper_bound) {
    ++st.accepted_by_upper_bound;
    if (!options.exact_distance_for_upper_bound_hits) {
      hits.push_back({clip, b.ub, true, b.ub});
      return;
    }
  }
  pending.add(clip, by_upper_bound);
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
  RefColumns owned;
  Result<const RefColumns*> got = columns_for(idx, options, &owned);
  if (!got.ok()) return got.status();
  const RefColumns& cols = **got;
  // Bounds over all M references, a block of rows at a time from the column
  // copy (vectorised; cheaper than each clip's M_s through an indirection).
  std::vector<Hit> hits;
  PendingDistances pending(eps, dist, options, st, hits);
  constexpr size_t kB = RefColumns::kBlock;
  float lb[kB], ub[kB];
  for (size_t first = 0; first < cols.rows; first += kB) {
    const uint64_t gone = sets ? sets->dropped_word(first / kB) : 0;
    const size_t count = std::min(kB, cols.rows - first);
    if (gone == (count == kB ? ~uint64_t{0} : (uint64_t{1} << count) - 1)) continue;
    bounds_block(cols, qd.data(), first, *slack, lb, ub);
    for (size_t b = 0; b < count; ++b)
      if (!((gone >> b) & 1))
        decide_clip(first + b, cols.ids[first + b], {lb[b], ub[b]}, eps, options, st, hits, pending);
  }
  pending.flush();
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
