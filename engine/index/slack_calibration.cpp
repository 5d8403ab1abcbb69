#include "engine/index/slack_calibration.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "engine/index/bounds.h"
#include "engine/index/dri_query.h"

namespace mocapdb::index {

namespace {

// The slack each true neighbour of one sample query needs (see the header).
void required_slacks(const DriIndex& idx, const SampleQuery& q, const PairDistance& dist, size_t k,
                     SlackCalibration& out, std::vector<double>& required) {
  QueryOptions options;
  options.exclude = q.clip;
  QueryStats st;
  auto neighbours = knn_scan(idx, k, [&](ClipId s, double above) { return dist(q.clip, s, above); }, options, &st);
  out.distance_calls += st.distances_computed;
  if (!neighbours.ok() || neighbours->empty()) return;

  std::vector<double> ubs;
  ubs.reserve(idx.rows.size());
  for (const ClipRow& row : idx.rows) {
    if (row.clip == q.clip) continue;
    ubs.push_back(bounds_over_list(q.ref_dist.data(), row.ref_dist.data(), row.ref_list.data(), row.ref_list.size()).ub);
  }
  const size_t kk = std::min(k, ubs.size());
  std::nth_element(ubs.begin(), ubs.begin() + static_cast<std::ptrdiff_t>(kk - 1), ubs.end());
  const double ub_k = ubs[kk - 1];

  for (const Hit& h : *neighbours) {
    const ClipRow* row = find_row(idx, h.clip);
    const double lb = bounds_over_all(q.ref_dist.data(), row->ref_dist.data(), idx.references.size()).lb;
    required.push_back(std::max({0.0, lb - h.distance, h.distance - ub_k}));
  }
  ++out.queries;
}

}  // namespace

Result<SlackCalibration> calibrate_slack(const DriIndex& idx, const PairDistance& dist, double target_recall,
                                         const SlackCalibrationOptions& options) {
  if (!(target_recall > 0 && target_recall <= 1)) {
    return Status::InvalidArgument("calibrate_slack: target recall must be in (0, 1], got " + std::to_string(target_recall));
  }
  if (options.k == 0) return Status::InvalidArgument("calibrate_slack: k must be >= 1");
  SlackCalibration out;
  std::vector<double> required;
  for (const SampleQuery& q : idx.samples) {
    if (options.max_queries != 0 && out.queries >= options.max_queries) break;
    if (q.ref_dist.size() != idx.references.size() || find_row(idx, q.clip) == nullptr) continue;
    required_slacks(idx, q, dist, options.k, out, required);
  }
  if (required.empty()) return Status::FailedPrecondition("calibrate_slack: no indexed sample query has neighbours");
  std::sort(required.begin(), required.end());
  out.pairs = required.size();
  const auto count_kept = [&](double slack) {
    return static_cast<double>(std::upper_bound(required.begin(), required.end(), slack) - required.begin());
  };
  const double pairs = static_cast<double>(required.size());
  const size_t rank = static_cast<size_t>(std::ceil(target_recall * pairs - 1e-9));
  // A relative hair above the measured need, so rounding in the query's own
  // bound arithmetic cannot undo it.
  out.slack = required[std::max<size_t>(rank, 1) - 1] * (1 + 1e-9);
  out.recall_at_zero = count_kept(0) / pairs;
  out.recall_at_slack = count_kept(out.slack) / pairs;
  return out;
}

}  // namespace mocapdb::index
