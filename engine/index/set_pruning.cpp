#include "engine/index/set_pruning.h"

#include <algorithm>

#include "engine/index/bounds.h"

namespace mocapdb::index {

SetPruner::SetPruner(const DriIndex& idx, std::span<const float> query_ref_dist, double slack)
    : idx_(idx),
      query_(query_ref_dist),
      slack_(slack),
      bits_((idx.rows.size() + 63) / 64, 0),
      far_done_(idx.references.size(), 0),
      near_done_(idx.references.size(), 0) {
  row_ids_.reserve(idx.rows.size());
  for (const ClipRow& row : idx.rows) row_ids_.push_back(row.clip);
}

uint64_t SetPruner::apply(double eps) {
  uint64_t dropped_now = 0;
  const size_t m = std::min({idx_.references.size(), idx_.far.size(), idx_.near.size()});
  for (size_t j = 0; j < m; ++j) {
    const Reference& r = idx_.references[j];
    if (!far_done_[j] && far_set_prunable(r, query_[j], eps, slack_)) {
      far_done_[j] = 1;
      dropped_now += mark(idx_.far[j]);
    }
    if (!near_done_[j] && near_set_prunable(r, query_[j], eps, slack_)) {
      near_done_[j] = 1;
      dropped_now += mark(idx_.near[j]);
    }
  }
  return dropped_now;
}

uint64_t SetPruner::mark(const std::vector<ClipId>& set) {
  const ClipId* ids = row_ids_.data();
  const size_t n = row_ids_.size();
  uint64_t newly = 0;
  size_t pos = 0;
  for (ClipId id : set) {
    if (pos >= n) break;
    // Gallop: every row before pos is < id, as the set is sorted.
    size_t lo = pos, step = 1;
    while (lo + step < n && ids[lo + step] < id) lo += step, step *= 2;
    const size_t hi = std::min(lo + step + 1, n);
    const size_t at = static_cast<size_t>(std::lower_bound(ids + lo, ids + hi, id) - ids);
    pos = at;
    if (at < n && ids[at] == id) {
      uint64_t& word = bits_[at / 64];
      const uint64_t bit = uint64_t{1} << (at % 64);
      newly += (word & bit) == 0;
      word |= bit;
      pos = at + 1;
    }
  }
  return newly;
}

}  // namespace mocapdb::index
