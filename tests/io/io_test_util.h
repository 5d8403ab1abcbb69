// Helpers shared by the io tests: file text, an independent forward-kinematics
// implementation of the motion.h contract, and frame counts read straight
// from file headers.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "engine/io/motion.h"

namespace mocapdb::testing {

inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

using M3 = std::array<double, 9>;

inline M3 mul(const M3& a, const M3& b) {
  M3 r{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) r[i * 3 + j] += a[i * 3 + k] * b[k * 3 + j];
  return r;
}

inline M3 axis_rotation(int axis, double degrees) {
  double a = degrees * M_PI / 180.0, c = std::cos(a), s = std::sin(a);
  if (axis == 0) return {1, 0, 0, 0, c, -s, 0, s, c};
  if (axis == 1) return {c, 0, s, 0, 1, 0, -s, 0, c};
  return {c, -s, 0, s, c, 0, 0, 0, 1};
}

// World positions (x, y, z per joint) of frame f per the motion.h contract.
inline std::vector<double> world_positions(const io::Motion& m, std::uint64_t f) {
  std::vector<M3> global(m.joints.size());
  std::vector<double> pos(m.joints.size() * 3);
  const double* row = m.frame(f);
  for (std::size_t j = 0; j < m.joints.size(); ++j) {
    const io::JointDef& jd = m.joints[j];
    M3 c = jd.pre_rotation;
    M3 ct = {c[0], c[3], c[6], c[1], c[4], c[7], c[2], c[5], c[8]};
    M3 local = c;
    std::array<double, 3> t = jd.offset;
    for (std::size_t i = 0; i < jd.channels.size(); ++i) {
      int ch = static_cast<int>(jd.channels[i]);
      double v = row[jd.channel_begin + i];
      if (ch < 3) t[static_cast<std::size_t>(ch)] = v;
      else local = mul(local, axis_rotation(ch - 3, v));
    }
    local = mul(local, ct);
    if (jd.parent < 0) {
      global[j] = local;
      for (int k = 0; k < 3; ++k) pos[j * 3 + k] = t[k];
    } else {
      auto p = static_cast<std::size_t>(jd.parent);
      const M3& g = global[p];
      global[j] = mul(g, local);
      for (int k = 0; k < 3; ++k)
        pos[j * 3 + k] = pos[p * 3 + k] + g[k * 3] * t[0] + g[k * 3 + 1] * t[1] + g[k * 3 + 2] * t[2];
    }
  }
  return pos;
}

// Bit-exact comparison of two doubles (so -0 != 0 and values must match
// exactly).
inline bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

}  // namespace mocapdb::testing
