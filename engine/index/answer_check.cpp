// answer_check (query_common.h): what an index query's answers say about
// the slack's bounds on this query.
#include <algorithm>
#include <cmath>

#include "engine/index/bounds.h"
#include "engine/index/query_common.h"

namespace mocapdb::index {

namespace {

bool answered(const std::vector<Hit>& hits, ClipId clip) {
  return std::any_of(hits.begin(), hits.end(), [clip](const Hit& h) { return h.clip == clip; });
}

}  // namespace

AnswerCheck check_answers(const DriIndex& idx, const RefColumns& cols, std::span<const float> qd,
                          const QueryOptions& options, size_t k, double eps,
                          const std::vector<Hit>& hits) {
  AnswerCheck out;
  // The nearest answers' own reference bounds against their exact
  // distances: as many as the calibration's neighbours per query (farther
  // answers need more slack by nature, so a maximum over all of a large k
  // or radius would say nothing about this query).
  // A k-NN of k >= the indexed clips prunes nothing (its radius stays
  // infinite): its answers are exact whatever their bounds say.
  const size_t measured = k > 0 && k >= idx.rows.size() ? 0 : std::min(hits.size(), kAnswersChecked);
  for (size_t i = 0; i < measured; ++i) {
    const Hit& h = hits[i];
    if (h.by_upper_bound && !options.exact_distance_for_upper_bound_hits) continue;  // its distance is the bound
    const ClipRow* row = find_row(idx, h.clip);
    if (row == nullptr) continue;
    for (size_t j = 0; j < qd.size(); ++j) {
      const double a = qd[j], b = row->ref_dist[j];
      const double over = std::fabs(a - b) - kRoundingMargin * (a + b) - h.distance;
      if (over > 0) out.slack_needed = std::max(out.slack_needed, over / std::max(a, b));
    }
  }
  // Reference clips are answers whose distance is known: one the answers
  // should hold but lack was pruned by bounds that did not hold.
  const bool full = k > 0 && hits.size() >= k;
  const double worst = hits.empty() ? 0 : hits.back().score;
  for (size_t j = 0; j < idx.references.size(); ++j) {
    const ClipId clip = idx.references[j].clip;
    const ClipRow* row = find_row(idx, clip);
    if (row == nullptr || !eligible(options, clip)) continue;
    const double d = qd[j];
    bool belongs;
    if (k == 0) {
      belongs = d * (1 + kRoundingMargin) < eps;
    } else if (!full) {
      belongs = true;
    } else {
      const double offset = options.hub_weight * cols.hub[static_cast<size_t>(row - idx.rows.data())];
      belongs = hub_score(d * (1 + kRoundingMargin), offset, options.hub_weight) < worst;
    }
    if (belongs && !answered(hits, clip)) ++out.references_missed;
  }
  return out;
}

}  // namespace mocapdb::index
