// Up axis, standing height and length unit of a mapped skeleton: what the
// normalisation of METHOD.md §1 needs to make different skeletons comparable.
//
// Height. A standing height is estimated from bone lengths, not from a pose
// (clips may crouch, lie or jump throughout): shin + thigh (mean of both
// sides) + the drop from the root to the hip joints along the trunk +
// root->chest->neck->head, divided by kHeightFromChain. That constant adds
// what no canonical joint covers — the ankle's height above the floor
// (~0.04 H) and the head joint to the top of the skull (~0.10 H), after
// Drillis & Contini's segment proportions. Lengths are medians over up to 16
// evenly spaced frames, so one odd frame cannot move them.
//
// Units. When Motion::metres_per_unit > 0 (ASF states its unit) it is used
// as given. Otherwise (BVH) the unit is chosen from known mocap units — m, cm,
// mm, inch, foot and the CMU conversion unit (inch / 0.45) — as the one that
// puts the height closest to 1.7 m within [1.2, 2.3] m; when none does, the
// height is assumed to be 1.7 m (metres_inferred_from_prior = true). Features
// divide lengths by the height in file units, so this choice only affects the
// reported metres, never the features.
//
// Up axis. BVH and ASF are Y-up by convention, and a clip's geometry alone
// cannot tell "lying in a Y-up file" from "standing in a Z-up file"; the floor
// can. The floor is the plane up = 0 of the file (as in the CMU and Bandai
// data), so a direction is floor-consistent when, over the sampled frames,
// no canonical joint is below -0.05 H and the lowest is under 0.25 H.
// +Y is used when it is floor-consistent; otherwise the floor-consistent
// direction along which head - mid-ankle extends most (at least 0.3 H);
// otherwise (floor not at 0) the head direction, +Y unless another axis is
// 1.5x larger. Z-up and X-up files are rotated to Y-up.
//
// Thread-safety: pure functions.
#pragma once

#include <array>
#include <cstdint>
#include <string_view>

#include "engine/io/motion.h"
#include "engine/skeleton/canonical.h"
#include "engine/skeleton/joint_mapping.h"
#include "mocapdb/status.h"

namespace mocapdb::skeleton {

constexpr double kHeightFromChain = 0.86;
constexpr double kPriorHeightMetres = 1.7;

struct BodyScale {
  // Row-major rotation taking file coordinates to Y-up coordinates.
  std::array<double, 9> to_y_up{1, 0, 0, 0, 1, 0, 0, 0, 1};
  char up_axis_name[3] = "+Y";       // "+Y", "-Y", "+Z", "-Z", "+X", "-X"
  double height_units = 0;           // estimated standing height, file units (> 0)
  double metres_per_unit = 0;        // file unit in metres (> 0)
  double height_m = 0;               // height_units * metres_per_unit
  bool metres_inferred_from_prior = false;
};

// Positions of the 16 canonical joints (16 x 3, file units) at `frame`.
// REQUIRES: validate_motion and check_mapping passed; frame < frame_count.
void canonical_positions(const io::Motion& motion, const JointMapping& mapping, std::uint64_t frame,
                         double* world_scratch /* joints*3 */, double* out /* 16*3 */);

// Estimates the body scale of a validated, mapped motion. InvalidArgument
// (prefixed with source_name) when the skeleton has no length (all canonical
// joints coincide) or positions are not finite.
Result<BodyScale> estimate_body_scale(const io::Motion& motion, const JointMapping& mapping,
                                      std::string_view source_name);

// The same from canonical positions of sampled frames (frames x 16 x 3, file
// units) and the file's own unit (0 = unknown); exposed for tests.
Result<BodyScale> estimate_body_scale_from_samples(const double* positions, size_t frames,
                                                   double file_metres_per_unit, std::string_view source_name);

}  // namespace mocapdb::skeleton
