#include "engine/index/slack_calibration.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <string>

#include "engine/core/portable_random.h"
#include "engine/index/bounds.h"
#include "engine/index/dri_query.h"

namespace mocapdb::index {

namespace {

// The slack each true neighbour of one query clip needs (see the header):
// from one exact scan for its k + skip nearest clips, the pairs of the plain
// query (ranks 0..k-1) and, with skip > 0, those of the query without its
// `skip` nearest clips (ranks skip..skip+k-1; the skipped clips are neither
// answers nor upper bounds, as under a filter that excludes them).
void required_slacks(const DriIndex& idx, const ClipRow& q, const PairDistance& dist, size_t k, size_t skip,
                     SlackCalibration& out, std::vector<double>& required) {
  QueryOptions options;
  options.exclude = q.clip;
  QueryStats st;
  auto ranked = knn_scan(idx, k + skip, [&](ClipId s, double above) { return dist(q.clip, s, above); }, options, &st);
  out.distance_calls += st.distances_computed;
  if (!ranked.ok() || ranked->empty()) return;

  // A k-NN query tightens its radius to the k-th smallest upper bound, so the
  // neighbour of rank r survives every k >= r when d <= U_r / (1 - s): the
  // r smallest upper bounds (slack 0) of the eligible clips are what matter.
  // With fewer than r eligible clips a query applies no tightening.
  const size_t m = idx.references.size();
  std::vector<std::pair<double, ClipId>> ubs;  // (upper bound, clip), the k + skip smallest first
  ubs.reserve(idx.rows.size());
  for (const ClipRow& row : idx.rows)
    if (row.clip != q.clip) ubs.emplace_back(bounds_over_all(q.ref_dist.data(), row.ref_dist.data(), m, 0).ub, row.clip);
  const size_t head = std::min(k + skip, ubs.size());
  std::partial_sort(ubs.begin(), ubs.begin() + static_cast<std::ptrdiff_t>(head), ubs.end());

  auto measure = [&](size_t first) {
    std::vector<ClipId> skipped;
    for (size_t i = 0; i < first; ++i) skipped.push_back((*ranked)[i].clip);
    std::sort(skipped.begin(), skipped.end());
    std::vector<double> eligible_ubs;  // the k smallest of the eligible clips
    for (size_t i = 0; i < head && eligible_ubs.size() < k; ++i)
      if (!std::binary_search(skipped.begin(), skipped.end(), ubs[i].second)) eligible_ubs.push_back(ubs[i].first);
    for (size_t rank = first; rank < ranked->size() && rank < first + k; ++rank) {
      const Hit& h = (*ranked)[rank];
      const ClipRow* row = find_row(idx, h.clip);
      const size_t r = rank - first;
      const double ub_r = r < eligible_ubs.size() ? eligible_ubs[r] : std::numeric_limits<double>::infinity();
      double need = h.distance > 0 ? 1 - ub_r / h.distance : 0;
      for (size_t j = 0; j < m; ++j) {
        const double a = q.ref_dist[j], b = row->ref_dist[j];
        const double over = std::fabs(a - b) - kRoundingMargin * (a + b) - h.distance;
        if (over > 0) need = std::max(need, over / std::max(a, b));
      }
      required.push_back(std::max(0.0, need));
    }
  };
  measure(0);
  if (skip > 0 && ranked->size() > skip) measure(skip);
  ++out.queries;
}

}  // namespace

Result<SlackCalibration> calibrate_slack(const DriIndex& idx, const PairDistance& dist, double target_recall,
                                         const SlackCalibrationOptions& options) {
  if (!(target_recall > 0 && target_recall <= 1)) {
    return Status::InvalidArgument("calibrate_slack: target recall must be in (0, 1], got " + std::to_string(target_recall));
  }
  if (options.k == 0) return Status::InvalidArgument("calibrate_slack: k must be >= 1");
  if (idx.rows.size() < 2) return Status::FailedPrecondition("calibrate_slack: the index needs at least 2 clips");
  // Reference clips are not sampled: their own reference makes their bounds
  // exact, which would understate the slack other queries need.
  std::vector<ClipId> refs;
  for (const Reference& r : idx.references) refs.push_back(r.clip);
  std::sort(refs.begin(), refs.end());
  std::vector<size_t> order;
  for (size_t i = 0; i < idx.rows.size(); ++i)
    if (!std::binary_search(refs.begin(), refs.end(), idx.rows[i].clip)) order.push_back(i);
  SeededRng rng(options.seed);
  seeded_shuffle(order.begin(), order.end(), rng);
  if (options.max_queries != 0 && order.size() > options.max_queries) order.resize(options.max_queries);
  SlackCalibration out;
  std::vector<double> required;
  // Keep at least half of the other clips eligible in the far measurement.
  const size_t skip = std::min(options.far_skip, (idx.rows.size() - 1) / 2);
  for (size_t i : order) required_slacks(idx, idx.rows[i], dist, options.k, skip, out, required);
  if (required.empty()) return Status::FailedPrecondition("calibrate_slack: no query clip has neighbours");
  std::sort(required.begin(), required.end());
  out.pairs = required.size();
  const auto count_kept = [&](double slack) {
    return static_cast<double>(std::upper_bound(required.begin(), required.end(), slack) - required.begin());
  };
  const double pairs = static_cast<double>(required.size());
  // The sample's recall estimates the database's: allow z = 2 binomial
  // standard deviations fewer misses than the target's share, so the target
  // holds beyond the sample (measured at 20 000 clips: the plain quantile gave
  // 0.986 for a 0.99 target; pairs of one query are correlated, so this is a
  // margin rather than an exact confidence level).
  // On a sample too small for that margin to leave a single miss (fewer than
  // ~4 t / (1 - t) pairs: ~400 at 0.99, a database of a few dozen clips) it
  // would demand every sampled neighbour and drive the slack to its cap; the
  // plain quantile is used there instead.
  const double margin = 2.0 * std::sqrt(pairs * target_recall * (1 - target_recall));
  const double allowed_misses = (1 - target_recall) * pairs - margin >= 1 ? (1 - target_recall) * pairs - margin
                                                                          : (1 - target_recall) * pairs;
  const size_t rank = static_cast<size_t>(std::ceil(pairs - std::floor(allowed_misses + 1e-9) - 1e-9));
  // A hair above the measured need, so rounding in the query's own bound
  // arithmetic cannot undo it; below 1, where the bounds would vanish.
  out.slack = std::min(required[std::max<size_t>(rank, 1) - 1] * (1 + 1e-9) + 1e-12, 0.999);
  if (required[std::max<size_t>(rank, 1) - 1] == 0) out.slack = 0;
  out.recall_at_zero = count_kept(0) / pairs;
  out.recall_at_slack = count_kept(out.slack) / pairs;
  return out;
}

}  // namespace mocapdb::index
