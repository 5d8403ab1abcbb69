// EndpointTable (declared in lower_bounds.h): LB_Kim's frames and the ERP
// sums of many sequences, in blocks of kLanes entries, and the bounds of a
// whole block at once.
//
// Bit for bit: every per-entry sum here is the scalar one's, term for term
// in the same order (a lane per entry, the loop over dimensions outside),
// and this file, lower_bounds.cpp and cascade.cpp are compiled without FMA
// contraction (CMakeLists.txt), so that no build fuses the vector and the
// scalar forms differently.
#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstring>

#include "engine/distance/lower_bounds.h"

namespace mocapdb::distance {

namespace {

constexpr uint32_t kLanes = EndpointTable::kLanes;
constexpr uint32_t kSlots = EndpointTable::kSlots;

// Slot of frame j (one of 0, 1, m - 2, m - 1) in an EndpointTable entry.
inline uint32_t endpoint_slot(uint32_t j, uint32_t m) {
  if (j + 1 == m) return 3;
  if (j + 2 == m) return 2;
  return j;  // 0 or 1
}

// The frames LB_Kim reads of an m-frame sequence, by slot.
inline void pick_frames(uint32_t m, uint32_t* pick) {
  pick[0] = 0;
  pick[1] = std::min(1u, m - 1);
  pick[2] = m >= 2 ? m - 2 : 0;
  pick[3] = m - 1;
}

// frame_sq_dist(x, column) for a column of the table: values `stride` apart.
inline float column_sq_dist(const float* x, const float* column, uint32_t dims, size_t stride) {
  float s = 0.0f;
  for (uint32_t k = 0; k < dims; ++k) {
    const float t = x[k] - column[k * stride];
    s += t * t;
  }
  return s;
}

// Four floats (GCC's vector extension, an SSE register on x86-64; 16 bytes
// keep the ABI of every target); a block's kLanes lanes are two of them.
typedef float Quad __attribute__((vector_size(4 * sizeof(float))));
constexpr uint32_t kQuads = kLanes / 4;
static_assert(kLanes % 4 == 0);

inline Quad load_quad(const float* p) {
  Quad v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

}  // namespace

void EndpointTable::start_entry() {
  if (frames.size() % kLanes == 0) {
    values.resize(values.size() + static_cast<size_t>(kSlots) * dims * kLanes, 0.0f);
    if (with_sums_) sums.resize(sums.size() + static_cast<size_t>(dims) * kLanes, 0.0f);
  }
}

void EndpointTable::put_frames(SeqView s) {
  start_entry();
  const size_t entry = frames.size(), base = entry / kLanes * kSlots * dims * kLanes, lane = entry % kLanes;
  uint32_t pick[kSlots];
  pick_frames(s.frames, pick);
  for (uint32_t slot = 0; slot < kSlots; ++slot) {
    const float* f = s.frame(pick[slot]);
    for (uint32_t k = 0; k < dims; ++k) values[base + (static_cast<size_t>(slot) * dims + k) * kLanes + lane] = f[k];
  }
  frames.push_back(s.frames);
}

void EndpointTable::append(SeqView s) {
  assert(!with_sums_);
  put_frames(s);
}

void EndpointTable::append(SeqView s, const float* frame_sum, float norm_sum) {
  assert(with_sums_);
  put_frames(s);
  const size_t entry = frames.size() - 1, base = entry / kLanes * dims * kLanes, lane = entry % kLanes;
  for (uint32_t k = 0; k < dims; ++k) sums[base + static_cast<size_t>(k) * kLanes + lane] = frame_sum[k];
  norms.push_back(norm_sum);
}

void EndpointTable::append_missing() {
  start_entry();
  frames.push_back(0);
  if (with_sums_) norms.push_back(0.0f);
}

double lb_kim_sq(SeqView a, const EndpointTable& table, size_t entry) {
  const uint32_t m = table.frames[entry];
  if (m == 0) return kInfinity;
  const uint32_t n = a.frames, d = table.dims;
  const float* base = table.values.data() + entry / kLanes * kSlots * d * kLanes + entry % kLanes;
  return lb_kim_from_costs(n, m, [&](uint32_t i, uint32_t j) {
    const float* column = base + static_cast<size_t>(endpoint_slot(j, m)) * d * kLanes;
    return static_cast<double>(column_sq_dist(a.frame(i), column, d, kLanes));
  });
}

void lb_kim_block_sq(SeqView a, const EndpointTable& table, size_t block, double* out) {
  const size_t first = block * kLanes;
  const size_t count = std::min<size_t>(kLanes, table.size() - first);
  const uint32_t n = a.frames, d = table.dims;
  // The vector form covers queries and entries of >= 4 frames (slot s is
  // frame 0, 1, m-2, m-1 in turn); shorter ones, and missing entries, take
  // the scalar form.
  bool any_short = n < 4;
  for (size_t l = 0; l < count && !any_short; ++l) any_short = table.frames[first + l] < 4;
  if (n >= 4) {
    // The eight (query frame, slot) sums LB_Kim reads: the first and the
    // last cell, and the three candidates for the second and the
    // second-to-last.
    const float *q0 = a.frame(0), *q1 = a.frame(1), *q2 = a.frame(n - 2), *q3 = a.frame(n - 1);
    const float* base = table.values.data() + block * kSlots * d * kLanes;
    for (uint32_t h = 0; h < kQuads; ++h) {
      Quad s00{}, s33{}, s10{}, s01{}, s11{}, s23{}, s32{}, s22{};
      for (uint32_t k = 0; k < d; ++k) {
        const float* at = base + static_cast<size_t>(k) * kLanes + 4 * h;
        const size_t slot = static_cast<size_t>(d) * kLanes;
        const Quad v0 = load_quad(at), v1 = load_quad(at + slot), v2 = load_quad(at + 2 * slot),
                   v3 = load_quad(at + 3 * slot);
        // s += (the query's value, broadcast, - the lanes' values)^2.
        const auto add = [](Quad& sum, float q, Quad v) {
          const Quad t = q - v;
          sum += t * t;
        };
        add(s00, q0[k], v0);
        add(s33, q3[k], v3);
        add(s10, q1[k], v0);
        add(s01, q0[k], v1);
        add(s11, q1[k], v1);
        add(s23, q2[k], v3);
        add(s32, q3[k], v2);
        add(s22, q2[k], v2);
      }
      // By query row (0, 1, n-2, n-1 as 0-3) and slot: the sums computed.
      const Quad* sums[4][4] = {{&s00, &s01, nullptr, nullptr},
                                {&s10, &s11, nullptr, nullptr},
                                {nullptr, nullptr, &s22, &s23},
                                {nullptr, nullptr, &s32, &s33}};
      for (uint32_t j = 0; j < 4; ++j) {
        const size_t l = 4 * h + j;
        if (l >= count) break;
        const uint32_t m = table.frames[first + l];
        if (m < 4) continue;
        out[l] = lb_kim_from_costs(n, m, [&](uint32_t qi, uint32_t tj) {
          const uint32_t row = qi < 2 ? qi : qi == n - 2 ? 2 : 3;
          return static_cast<double>((*sums[row][endpoint_slot(tj, m)])[j]);
        });
      }
    }
  }
  if (any_short) {
    for (size_t l = 0; l < count; ++l)
      if (n < 4 || table.frames[first + l] < 4) out[l] = lb_kim_sq(a, table, first + l);
  }
  for (size_t l = count; l < kLanes; ++l) out[l] = kInfinity;
}

void erp_sums_bound_block(const float* a_sum, float a_norm, const EndpointTable& table, size_t block, double* out) {
  const size_t first = block * kLanes;
  const size_t count = std::min<size_t>(kLanes, table.size() - first);
  if (!table.has_sums()) {  // REQUIRES broken: a defined answer (no term), not a read past the sums
    std::fill(out, out + kLanes, 0.0);
    return;
  }
  const uint32_t d = table.dims;
  const float* base = table.sums.data() + block * d * kLanes;
  double diff_sq[kLanes] = {}, magnitude[kLanes] = {};
  for (uint32_t k = 0; k < d; ++k) {
    const double a = a_sum[k], fa = std::fabs(a);
    for (uint32_t l = 0; l < kLanes; ++l) {
      const double b = base[static_cast<size_t>(k) * kLanes + l];
      const double t = a - b;
      diff_sq[l] += t * t;
      magnitude[l] += fa + std::fabs(b);
    }
  }
  // As erp_sums_bound (lower_bounds.cpp), lane by lane.
  for (size_t l = 0; l < count; ++l) {
    const double b_norm = table.norms[first + l];
    const double by_sum = std::sqrt(diff_sq[l]) - std::ldexp(magnitude[l], -16);
    const double norms = std::fabs(double{a_norm} - b_norm) - std::ldexp(double{a_norm} + b_norm, -16);
    out[l] = std::max({0.0, by_sum, norms});
  }
  for (size_t l = count; l < kLanes; ++l) out[l] = 0.0;
}

}  // namespace mocapdb::distance
