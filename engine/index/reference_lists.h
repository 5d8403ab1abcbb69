// §3.2 map_db_to_refs: each clip's reference list M_s, chosen greedily as the
// references that abandon the clip for the most stored sample queries, and
// the references' benefit Be[r]. Internal to engine/index.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "engine/index/dri.h"

namespace mocapdb::index {

// Holds the sample queries' reference distances transposed (per reference,
// contiguous) and chooses lists for one clip at a time. Not thread-safe.
class ReferenceListChooser {
 public:
  // `usable[j]` false excludes reference j. `eps` is the absolute ε of the
  // abandon test |d(q,r) - d(r,s)| > ε.
  ReferenceListChooser(const std::vector<SampleQuery>& samples, size_t references, double eps,
                       size_t per_clip_refs, std::vector<char> usable);

  // Returns M_s for a clip with distances `ref_dist` (size M). Adds each
  // pick's marginal gain (newly abandoned sample queries) to benefit[j] when
  // benefit is non-null. Ties (and picks after every query is covered) go to
  // the nearest reference, whose upper bound is the tightest.
  std::vector<uint16_t> choose(std::span<const float> ref_dist, uint64_t* benefit);

 private:
  size_t references_, queries_, words_, per_clip_;
  double eps_;
  std::vector<char> usable_;
  std::vector<float> sample_dist_;  // [j * queries_ + q] = d(q, r_j)
  std::vector<uint64_t> masks_;     // [j * words_ + w]: queries r_j abandons (scratch)
  std::vector<uint64_t> covered_;   // scratch
};

// Assigns every row's M_s and the references' benefit; then drops references
// whose benefit per sample query is below params.min_benefit (keeping at
// least per_clip_refs), compacting every reference-indexed array, and
// reassigns the lists over the survivors. Sets far/near to empty vectors.
void map_db_to_refs(DriIndex& idx);

}  // namespace mocapdb::index
