// Per-frame feature vectors of a clip (METHOD.md §1): the paper's three
// groups — joint positions, joint angles, joint velocities — for the 16
// canonical joints, after normalisation.
//
// Normalisation, in order:
//  1. Resample to options.fps by linear interpolation of the canonical joint
//     positions (output frame k is time k / fps; frames = floor(duration * fps)
//     + 1). Positions, not rotations, because every feature below is built from
//     positions, and interpolating positions needs no per-convention rotation
//     handling. With options.smooth, the mean of the source frames within
//     half an output period instead (anti-aliasing; off by default).
//  2. Rotate to Y-up (skeleton::BodyScale) and divide every length by the
//     estimated standing height in file units: features are unit-free, so a
//     child and an adult, or a cm and an inch file, doing the same motion
//     compare.
//  3. Heading frame per frame: facing = (left - right across the hips and the
//     shoulders, horizontal) x up; the frame rotates world vectors about the
//     vertical so that facing is +Z and the character's left is +X. Facing from
//     positions rather than from the root rotation because root rest frames
//     differ between conventions (Bandai's hips are rolled by ~90°). When the
//     across vector has no horizontal part (lying on one side, hips and
//     shoulders stacked vertically), the previous frame's heading is kept
//     (the first valid one for leading frames, 0 if none).
//  4. Root-relative positions in the heading frame remove yaw and horizontal
//     translation.
//
// Layout of one row (kFeatureDim floats, group-major so that groups are
// contiguous for standardisation): value[g * 48 + joint * 3 + axis],
// g = 0 positions, 1 angles, 2 velocities; joint in CanonicalJoint order;
// axis x (left), y (up), z (forward) of the heading frame.
//  positions   joint != root: (p_joint - p_root) / H in the heading frame.
//              root: (root height above the floor / H, lower ankle's height
//              above the floor / H (contact vs. airborne), trunk uprightness:
//              the up component of the unit root->neck vector).
//  angles      joint != root: unit direction of the bone from the canonical
//              parent to the joint, in the heading frame (zero for a bone of
//              zero length). Bone directions rather than exponential maps of
//              local rotations, because local rotations depend on each
//              convention's rest pose (T-pose, A-pose, rolled bones) while
//              directions mean the same thing for every skeleton.
//              root: unit trunk normal, (across x (neck - root)), in the heading
//              frame — captures bowing, leaning back, lying and flips.
//  velocities  joint != root: time derivative of the joint's position feature
//              (heights per second; the pose's own motion, not the body's).
//              root: (lateral, yaw rate, forward): horizontal root velocity in
//              the heading frame in heights per second (x, z) and the heading's
//              rate in radians per second (y, positive turning left, i.e.
//              counter-clockwise seen from above). These separate walk,
//              walk-back, side steps and turns.
//              Central differences; one-sided at the ends; zeros for a 1-frame
//              clip.
// Mirroring the clip (x -> -x) swaps left and right joints and negates every
// x component — and the root's yaw rate (slot y of the root velocity).
//
// No NaN or inf is ever produced: inputs with non-finite positions are
// rejected, zero-length vectors give zeros.
//
// Thread-safety: pure functions; distinct calls may run in parallel.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "engine/io/motion.h"
#include "engine/skeleton/joint_mapping.h"
#include "mocapdb/status.h"

namespace mocapdb::features {

constexpr int kFeatureDim = 144;  // 16 joints x (3 position + 3 angle + 3 velocity)
constexpr int kGroupDim = 48;     // one group: 16 joints x 3
constexpr int kPositionOffset = 0, kAngleOffset = 48, kVelocityOffset = 96;

struct FeatureOptions {
  double fps = 10.0;           // output frame rate, (0, 1000]
  float position_weight = 1;   // applied by FeatureStats (see fit_feature_stats)
  float angle_weight = 1;
  // The database default is 1 (mocapdb/options.h BuildOptions, measured in
  // docs/DEFAULTS.md Round 7: 2 separates the dev data's contents slightly
  // better, 1 finds clips of unseen styles far better).
  float velocity_weight = 1;
  // Extra factor on the root's 3 position slots (heights, uprightness) and 3
  // velocity slots (lateral, yaw rate, forward), on top of their group weight.
  // They are 6 of 144 numbers but carry what separates walk / walk-back /
  // walk-left / turns / run. Measured (1-NN and precision@5 of content, DTW on
  // standardised features, leave-one-out): Bandai dataset-1 (174 clips, 17
  // contents x 10 styles) 1: 0.575 / 0.569, 3: 0.684 / 0.631, 5: 0.707 / 0.670,
  // 8: 0.730 / 0.679; Bandai dataset-2 (175-clip subset) 1: 1.0 / 0.925,
  // 3: 1.0 / 0.957, 5: 1.0 / 0.958. 5 is the default; 1 disables it.
  float root_weight = 5;
  // How the standardisation scale is shared (fit_feature_stats): 0 = one
  // scale per group (the group's RMS standard deviation), 1 = every
  // dimension its own standard deviation, in between the geometric blend
  // rms^(1 - a) * std_i^a. In [0, 1].
  float per_dimension_scale = 0;
  // Resampling: false = linear interpolation at each output time (step 1
  // above); true = the mean of the source frames within half an output
  // period of it (anti-aliasing before velocities are differenced).
  // Measured (docs/DEFAULTS.md): same P@1 / P@10, mAP +0.011. Off because
  // it changes the stored raw features, which carry no version yet.
  bool smooth = false;
  // Extra factor per canonical joint (CanonicalJoint order) on the joint's
  // slots in all three groups (the root's: its 9 root slots), applied by
  // fit_feature_stats after the group scale. All 1 = off.
  std::array<float, 16> joint_weights = {1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1};
};

struct ClipFeatures {
  std::uint32_t frames = 0;    // after resampling to options.fps
  std::vector<float> values;   // frames x kFeatureDim, row-major, contiguous, RAW (not standardised)
  double height_m = 0;         // estimated standing height in metres
  double metres_per_unit = 0;  // file units -> metres, as inferred (or as the file stated)
};

// Features of a whole clip. Errors (InvalidArgument): invalid motion
// (skeleton::validate_motion), invalid mapping (skeleton::check_mapping),
// fps outside (0, 1000], a weight (root_weight and joint_weights too) negative or not finite,
// per_dimension_scale outside [0, 1], an output longer than 1 000 000 frames or 16x the
// input, non-finite joint positions (naming the first bad frame).
Result<ClipFeatures> compute_features(const io::Motion& motion, const skeleton::JointMapping& mapping,
                                      const FeatureOptions& options);

// The normalisation and features from canonical joint positions already
// resampled and Y-up: positions[frames x 16 x 3], file units; height_units > 0;
// fps > 0. Writes frames x kFeatureDim floats to out. Exposed so that the
// invariances (yaw, translation, mirror) can be tested on exact inputs.
// REQUIRES: all positions finite, frames >= 1.
void features_from_positions(const double* positions, std::uint32_t frames, double fps, double height_units,
                             float* out);

// Standardisation: x' = (x - mean[i]) * inv_scale[i]. mean is per dimension;
// the scale is one per group, the root-mean-square standard deviation over
// the group's 48 dimensions (so a group's internal proportions are kept and
// each group contributes comparably), and inv_scale = group weight / scale,
// times root_weight for the root's position and velocity slots (dimensions
// 0-2 and 96-98), times joint_weights[j] for joint j's slots in every
// group. A group with zero spread gets inv_scale = weight.
// per_dimension_scale = a > 0 replaces the group scale by
// rms^(1 - a) * std_i^a (clamped to [0, 1] here; compute_features rejects
// values outside). Measured worse on the dev data (docs/DEFAULTS.md): 0.
struct FeatureStats {
  std::array<float, kFeatureDim> mean;
  std::array<float, kFeatureDim> inv_scale;  // includes the group weight
};

// Fits on n_rows rows of kFeatureDim floats (a training sample); n_rows = 0
// gives mean 0 and inv_scale = weight. Accumulates in double.
// REQUIRES: the options' weights finite and >= 0 (compute_features checks).
FeatureStats fit_feature_stats(const float* rows, std::size_t n_rows, const FeatureOptions& options);

// In place on n_rows rows of kFeatureDim floats.
void standardize(const FeatureStats& stats, float* rows, std::size_t n_rows);

}  // namespace mocapdb::features
