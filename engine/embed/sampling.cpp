#include "engine/embed/sampling.h"

#include <algorithm>
#include <numeric>
#include <string>

namespace mocapdb::embed {
namespace {

__extension__ typedef unsigned __int128 u128;  // GCC/Clang; exact n * frames products

// SplitMix64: tiny, portable, and good enough to place frames in strata.
uint64_t splitmix64(uint64_t& state) {
  uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

// Largest-remainder apportionment of n over clips proportional to frames.
std::vector<uint64_t> apportion(std::span<const uint32_t> frames, uint64_t total, uint64_t n) {
  std::vector<uint64_t> quota(frames.size());
  std::vector<uint64_t> remainder(frames.size());
  uint64_t assigned = 0;
  for (size_t i = 0; i < frames.size(); ++i) {
    u128 share = static_cast<u128>(n) * frames[i];
    quota[i] = static_cast<uint64_t>(share / total);
    remainder[i] = static_cast<uint64_t>(share % total);
    assigned += quota[i];
  }
  std::vector<size_t> order(frames.size());
  std::iota(order.begin(), order.end(), size_t{0});
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return remainder[a] > remainder[b]; });
  // n - assigned < number of clips with a non-zero remainder, and a clip with
  // a non-zero remainder has quota < frames, so no clip exceeds its frames.
  for (size_t j = 0; assigned < n; ++j, ++assigned) ++quota[order[j]];
  return quota;
}

// q frames of a clip with f frames (q <= f): one integer from each stratum
// [s*f/q, (s+1)*f/q), which holds at least one integer because f/q >= 1.
void sample_clip(uint32_t clip, uint64_t f, uint64_t q, uint64_t seed,
                 std::vector<FrameRef>& out) {
  uint64_t state = seed ^ (0xd1b54a32d192ed03ULL * (static_cast<uint64_t>(clip) + 1));
  for (uint64_t s = 0; s < q; ++s) {
    uint64_t lo = static_cast<uint64_t>((static_cast<u128>(s) * f + q - 1) / q);
    uint64_t hi = static_cast<uint64_t>((static_cast<u128>(s + 1) * f + q - 1) / q);  // exclusive
    uint64_t width = hi - lo;
    uint64_t pick = lo + static_cast<uint64_t>((static_cast<u128>(splitmix64(state)) * width) >> 64);
    out.push_back({clip, static_cast<uint32_t>(pick)});
  }
}

}  // namespace

Result<std::vector<FrameRef>> sample_frames(std::span<const uint32_t> frames_per_clip, size_t n,
                                            uint64_t seed) {
  if (n == 0) return Status::InvalidArgument("sample_frames: n must be at least 1");
  if (frames_per_clip.size() > UINT32_MAX) {
    return Status::InvalidArgument("sample_frames: more than 2^32 clips");
  }
  uint64_t total = 0;
  for (uint32_t f : frames_per_clip) total += f;
  if (n > total) {
    return Status::InvalidArgument("sample_frames: asked for " + std::to_string(n) +
                                   " frames but the clips hold only " + std::to_string(total));
  }
  std::vector<uint64_t> quota = apportion(frames_per_clip, total, n);
  std::vector<FrameRef> out;
  out.reserve(n);
  for (size_t i = 0; i < frames_per_clip.size(); ++i) {
    if (quota[i] > 0) sample_clip(static_cast<uint32_t>(i), frames_per_clip[i], quota[i], seed, out);
  }
  return out;
}

}  // namespace mocapdb::embed
