// compute_features: validation, resampling of canonical positions to the
// output rate, then features_from_positions.
#include "engine/features/features.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "engine/skeleton/body_scale.h"
#include "engine/skeleton/forward_kinematics.h"

namespace mocapdb::features {
namespace {

constexpr int kPoseStride = skeleton::kCanonicalJointCount * 3;
constexpr double kMaxFps = 1000.0;
constexpr std::uint64_t kMaxOutputFrames = 1'000'000;
constexpr std::uint64_t kMaxUpsampling = 16;

Result<std::uint32_t> output_frame_count(const io::Motion& motion, double fps) {
  const double duration = static_cast<double>(motion.frame_count - 1) * motion.frame_time;
  // The epsilon keeps 30 fps -> 10 fps exact despite frame times like 0.0333333.
  const double frames = std::floor(duration * fps + 1e-6) + 1;
  if (!(frames <= static_cast<double>(kMaxOutputFrames)) ||
      frames > static_cast<double>(motion.frame_count * kMaxUpsampling + kMaxUpsampling)) {
    return Status::InvalidArgument("resampling to " + std::to_string(fps) + " fps would give " +
                                   std::to_string(frames) + " frames (limit 1000000 and 16x the input)");
  }
  return static_cast<std::uint32_t>(frames);
}

// Canonical positions (file units, Y-up) at every output frame.
Status resample_positions(const io::Motion& motion, const skeleton::JointMapping& mapping, double fps,
                          const std::array<double, 9>& to_y_up, std::uint32_t frames, double* out) {
  std::vector<double> world(motion.joints.size() * 3);
  double a[kPoseStride], b[kPoseStride];
  const double source_per_output = 1.0 / (fps * motion.frame_time);
  std::uint64_t loaded_a = UINT64_MAX, loaded_b = UINT64_MAX;
  for (std::uint32_t k = 0; k < frames; ++k) {
    const double s = std::min(k * source_per_output, static_cast<double>(motion.frame_count - 1));
    const auto s0 = static_cast<std::uint64_t>(s);
    const std::uint64_t s1 = std::min(s0 + 1, motion.frame_count - 1);
    const double w = s - static_cast<double>(s0);
    if (loaded_a != s0) {
      if (loaded_b == s0) {
        std::copy(b, b + kPoseStride, a);
      } else {
        skeleton::canonical_positions(motion, mapping, s0, world.data(), a);
      }
      loaded_a = s0;
    }
    if (loaded_b != s1) skeleton::canonical_positions(motion, mapping, s1, world.data(), b), loaded_b = s1;
    double* pose = out + std::size_t{k} * kPoseStride;
    for (int j = 0; j < skeleton::kCanonicalJointCount; ++j) {
      double p[3];
      for (int c = 0; c < 3; ++c) p[c] = a[j * 3 + c] + w * (b[j * 3 + c] - a[j * 3 + c]);
      for (int r = 0; r < 3; ++r) {
        pose[j * 3 + r] = to_y_up[r * 3] * p[0] + to_y_up[r * 3 + 1] * p[1] + to_y_up[r * 3 + 2] * p[2];
        if (!std::isfinite(pose[j * 3 + r])) {
          return Status::InvalidArgument("joint positions are not finite near source frame " + std::to_string(s0));
        }
      }
    }
  }
  return Status::OK();
}

// Anti-aliased variant (FeatureOptions::smooth): output frame k is the mean
// of the source frames within half an output period of its time k / fps
// (a box filter one output period wide; at least the nearest frame), so
// motion faster than the output rate is averaged out rather than aliased.
// Memory: one pose per source frame, proportional to the motion itself.
Status box_resample_positions(const io::Motion& motion, const skeleton::JointMapping& mapping, double fps,
                              const std::array<double, 9>& to_y_up, std::uint32_t frames, double* out) {
  const std::uint64_t n = motion.frame_count;
  std::vector<double> world(motion.joints.size() * 3), source(n * kPoseStride);
  for (std::uint64_t s = 0; s < n; ++s) skeleton::canonical_positions(motion, mapping, s, world.data(), &source[s * kPoseStride]);
  const double source_per_output = 1.0 / (fps * motion.frame_time);
  const double last = static_cast<double>(n - 1);
  for (std::uint32_t k = 0; k < frames; ++k) {
    const double centre = std::min(k * source_per_output, last);
    const double lo_t = std::clamp(std::ceil(centre - 0.5 * source_per_output), 0.0, last);
    const double hi_t = std::clamp(std::floor(centre + 0.5 * source_per_output), 0.0, last);
    auto lo = static_cast<std::uint64_t>(lo_t), hi = static_cast<std::uint64_t>(hi_t);
    if (lo > hi) lo = hi = static_cast<std::uint64_t>(std::llround(centre));
    double mean[kPoseStride] = {};
    for (std::uint64_t s = lo; s <= hi; ++s)
      for (int c = 0; c < kPoseStride; ++c) mean[c] += source[s * kPoseStride + c];
    const double inv = 1.0 / static_cast<double>(hi - lo + 1);
    double* pose = out + std::size_t{k} * kPoseStride;
    for (int j = 0; j < skeleton::kCanonicalJointCount; ++j) {
      const double* p = mean + j * 3;
      for (int r = 0; r < 3; ++r) {
        pose[j * 3 + r] = inv * (to_y_up[r * 3] * p[0] + to_y_up[r * 3 + 1] * p[1] + to_y_up[r * 3 + 2] * p[2]);
        if (!std::isfinite(pose[j * 3 + r])) {
          return Status::InvalidArgument("joint positions are not finite near source frame " + std::to_string(lo));
        }
      }
    }
  }
  return Status::OK();
}

}  // namespace

Result<ClipFeatures> compute_features(const io::Motion& motion, const skeleton::JointMapping& mapping,
                                      const FeatureOptions& options) {
  constexpr std::string_view kWhere = "features";
  MOCAPDB_RETURN_IF_ERROR(skeleton::validate_motion(motion, kWhere));
  MOCAPDB_RETURN_IF_ERROR(skeleton::check_mapping(motion, mapping, kWhere));
  if (!(options.fps > 0 && options.fps <= kMaxFps)) {
    return Status::InvalidArgument("features: fps must be in (0, 1000], got " + std::to_string(options.fps));
  }
  for (float weight : {options.position_weight, options.angle_weight, options.velocity_weight, options.root_weight}) {
    if (!(weight >= 0 && std::isfinite(weight))) {
      return Status::InvalidArgument("features: group weights must be finite and >= 0");
    }
  }
  for (float weight : options.joint_weights) {
    if (!(weight >= 0 && std::isfinite(weight))) {
      return Status::InvalidArgument("features: joint weights must be finite and >= 0");
    }
  }
  if (!(options.per_dimension_scale >= 0 && options.per_dimension_scale <= 1)) {
    return Status::InvalidArgument("features: per_dimension_scale must be in [0, 1]");
  }
  auto frames = output_frame_count(motion, options.fps);
  if (!frames.ok()) return frames.status().WithContext(kWhere);
  auto scale = skeleton::estimate_body_scale(motion, mapping, kWhere);
  if (!scale.ok()) return scale.status();
  std::vector<double> positions(std::size_t{*frames} * kPoseStride);
  Status resampled =
      options.smooth
          ? box_resample_positions(motion, mapping, options.fps, scale->to_y_up, *frames, positions.data())
          : resample_positions(motion, mapping, options.fps, scale->to_y_up, *frames, positions.data());
  if (!resampled.ok()) return resampled.WithContext(kWhere);
  ClipFeatures result;
  result.frames = *frames;
  result.values.resize(std::size_t{*frames} * kFeatureDim);
  features_from_positions(positions.data(), *frames, options.fps, scale->height_units, result.values.data());
  // Finite positions can still overflow once differenced (|p| near 1e308).
  for (float v : result.values) {
    if (!std::isfinite(v)) return Status::InvalidArgument("features: joint positions too large to normalise");
  }
  result.height_m = scale->height_m;
  result.metres_per_unit = scale->metres_per_unit;
  return result;
}

}  // namespace mocapdb::features
