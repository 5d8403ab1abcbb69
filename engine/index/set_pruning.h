// §4 step 2 as set algebra: the FAR/NEAR sets a query can drop at a radius are
// marked in a bitmap over row positions; dropped clips are never read again.
// Clip ids are mapped to row positions by galloping through a contiguous copy
// of the rows' sorted ids (made once per query, O(N) sequential), so marking a
// set of F ids costs O(F log(N/F)), not O(F log N) scattered reads. Internal.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "engine/index/dri.h"

namespace mocapdb::index {

// Borrows idx and query_ref_dist for its lifetime. Not thread-safe.
class SetPruner {
 public:
  SetPruner(const DriIndex& idx, std::span<const float> query_ref_dist, double slack);

  // Drops every set not yet dropped that is prunable at radius `eps`.
  // Radii may only shrink between calls. Returns the clips newly dropped.
  uint64_t apply(double eps);
  bool dropped(size_t row) const { return (bits_[row / 64] >> (row % 64)) & 1; }
  // Bit i: row 64 * word + i is dropped (rows past the end read as kept).
  uint64_t dropped_word(size_t word) const { return bits_[word]; }

 private:
  uint64_t mark(const std::vector<ClipId>& set);

  const DriIndex& idx_;
  std::span<const float> query_;
  double slack_;
  std::vector<ClipId> row_ids_;  // row_ids_[i] = idx.rows[i].clip
  std::vector<uint64_t> bits_;
  std::vector<char> far_done_, near_done_;
};

}  // namespace mocapdb::index
