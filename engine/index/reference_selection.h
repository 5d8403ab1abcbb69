// §3.1 choose_references: cluster a pool of clips by nearest-seed assignment
// (farthest-first seeds), take the cluster medoids as the sample S', rank
// every clip by the variance of its distances to S', and pick references in
// decreasing variance with ω-exclusion. Internal to engine/index.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "engine/index/dri.h"

namespace mocapdb::index {

// Counts oracle calls and remembers the first invalid answer, so the build
// stages can call it in tight loops and check once per stage.
class CheckedOracle {
 public:
  explicit CheckedOracle(const PairDistance& dist) : dist_(dist) {}
  // The full (unabandoned) distance; 0 and a recorded error on a bad answer.
  double operator()(ClipId a, ClipId b);
  Status status() const { return status_; }
  uint64_t calls() const { return calls_; }

 private:
  const PairDistance& dist_;
  Status status_;
  uint64_t calls_ = 0;
};

struct ReferenceChoice {
  std::vector<size_t> positions;            // indices into the clip list, selection order
  std::vector<double> mu;                   // mean distance of each reference to S'
  std::vector<std::vector<float>> columns;  // columns[j][i] = d(r_j, clips[i])
  std::vector<double> farthest;             // max_i d(r_j, clips[i])
  std::vector<size_t> medoids;              // S' as indices into the clip list
  double scale = 0;                         // median d(clip, s') over all pairs computed
  double omega = 0;                         // absolute ω = params.omega * scale
};

// REQUIRES: clips non-empty and unique. Chooses min(M, N) references unless
// ω-exclusion leaves no candidate earlier. Errors: the oracle's, as InvalidArgument.
Result<ReferenceChoice> choose_references(std::span<const ClipId> clips, CheckedOracle& dist,
                                          const DriParams& params);

}  // namespace mocapdb::index
