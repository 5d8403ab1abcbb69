// Shared pieces of the query paths: validation, eligibility, result order,
// timing. Internal to engine/index.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include "engine/index/dri_query.h"

namespace mocapdb::index {

inline Status validate_query(const DriIndex& idx, std::span<const float> query_ref_dist) {
  if (query_ref_dist.size() != idx.references.size()) {
    return Status::InvalidArgument("query has " + std::to_string(query_ref_dist.size()) +
                                   " reference distances, index has " + std::to_string(idx.references.size()));
  }
  for (float d : query_ref_dist) {
    if (!std::isfinite(d) || d < 0) {
      return Status::InvalidArgument("query reference distance " + std::to_string(d) + " (must be finite, >= 0)");
    }
  }
  return Status::OK();
}

inline Status validate_radius(double eps) {
  if (!(eps >= 0)) return Status::InvalidArgument("query radius must be >= 0, got " + std::to_string(eps));
  return Status::OK();
}

inline Status validate_hub_weight(const QueryOptions& options) {
  if (!(options.hub_weight >= 0 && options.hub_weight < 1))
    return Status::InvalidArgument("hub weight must be in [0, 1), got " + std::to_string(options.hub_weight));
  return Status::OK();
}

inline Result<double> effective_slack(const DriIndex& idx, const QueryOptions& options) {
  const double slack = options.slack < 0 ? idx.params.slack : options.slack;
  if (!(slack >= 0 && slack < 1))
    return Status::InvalidArgument("slack must be in [0, 1) (relative; rebuild an index made before v0.2 with build --reindex), got " +
                                   std::to_string(slack));
  return slack;
}

// InvalidArgument when `c` cannot be make_ref_columns(idx) (sizes disagree).
Status check_columns(const DriIndex& idx, const RefColumns& c);

// options.columns, or a temporary copy made into *owned.
inline Result<const RefColumns*> columns_for(const DriIndex& idx, const QueryOptions& options, RefColumns* owned) {
  if (options.columns == nullptr) {
    *owned = make_ref_columns(idx);
    return static_cast<const RefColumns*>(owned);
  }
  MOCAPDB_RETURN_IF_ERROR(check_columns(idx, *options.columns));
  return options.columns;
}

// Blocks of RefColumns::kBlock rows per part of a bounds pass over all rows
// (4 096 rows: enough work per part to cover handing it to a core).
constexpr size_t kBoundPartBlocks = 64;

// fn(part, begin, end) over [0, n) in parts of `per_part` items: through
// options.parallel_for when the index (`index_rows`) is large enough for the
// cores to pay, else in turn, in part order.
inline void for_parts(const QueryOptions& options, size_t index_rows, size_t n, size_t per_part,
                      const std::function<void(size_t, size_t, size_t)>& fn) {
  const size_t parts = (n + per_part - 1) / per_part;
  const auto run = [&](size_t part) { fn(part, part * per_part, std::min(n, (part + 1) * per_part)); };
  if (options.parallel_for && parts > 1 && index_rows >= QueryOptions::kParallelRows) {
    options.parallel_for(parts, run);
  } else {
    for (size_t part = 0; part < parts; ++part) run(part);
  }
}

inline bool eligible(const QueryOptions& options, ClipId clip) {
  return clip != options.exclude && (!options.filter || options.filter(clip));
}

inline bool hit_less(const Hit& a, const Hit& b) {
  return a.score != b.score ? a.score < b.score : a.clip < b.clip;
}

inline void sort_hits(std::vector<Hit>& hits) { std::sort(hits.begin(), hits.end(), hit_less); }

// What a query's answers say about the slack's bounds on this query
// (QueryStats::references_missed, answer_slack_needed over the first
// kAnswersChecked answers): `hits` sorted, of a k-NN (k > 0) or a range
// query at eps (k = 0). O(M (log N + |hits|)).
struct AnswerCheck {
  uint64_t references_missed = 0;
  double slack_needed = 0;
};
AnswerCheck check_answers(const DriIndex& idx, const RefColumns& cols, std::span<const float> qd,
                          const QueryOptions& options, size_t k, double eps, const std::vector<Hit>& hits);

// Fills stats->seconds on destruction when stats is non-null.
class QueryTimer {
 public:
  explicit QueryTimer(QueryStats* stats) : stats_(stats), start_(std::chrono::steady_clock::now()) {}
  ~QueryTimer() {
    if (stats_) stats_->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }
  QueryTimer(const QueryTimer&) = delete;
  QueryTimer& operator=(const QueryTimer&) = delete;

 private:
  QueryStats* stats_;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace mocapdb::index
