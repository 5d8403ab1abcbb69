// Which joint of a Motion plays each canonical role (METHOD.md §1).
//
// Built-in name tables, tried in this order, first complete match wins:
//   "cmu_bvh"  Hips, Spine4|Spine3|Chest2|Spine2|Spine1|Chest|Spine, Neck|Neck1, Head,
//              LeftArm|LeftShoulder, LeftForeArm|LeftElbow, LeftWrist|LeftHand,
//              LeftUpLeg|LeftHip, LeftLeg|LeftKnee, LeftAnkle|LeftFoot, Right...
//              (both CMU BVH conversions: the bvh11 one with LeftCollar/
//              LeftShoulder/LeftElbow and the cgspeed one with LeftArm/...)
//   "cmu_asf"  root, thorax|upperback, upperneck|lowerneck, head, lhumerus,
//              lradius, lwrist, lfemur, ltibia, lfoot, r...
//   "bandai"   Hips, Chest|Spine, Neck, Head, UpperArm_L, LowerArm_L, Hand_L,
//              UpperLeg_L, LowerLeg_L, Foot_L, ..._R
//   "mixamo"   mixamorig:Hips, Spine2|Spine1|Spine, Neck, Head, LeftArm,
//              LeftForeArm, LeftHand, LeftUpLeg, LeftLeg, LeftFoot (the prefix
//              may also be "mixamorigN:" or "mixamorig_")
//   "unreal"   pelvis, spine_05|spine_04|spine_03|spine_02, neck_01, head, upperarm_l, lowerarm_l,
//              hand_l, thigh_l, calf_l, foot_l, ..._r
//   "biped"    (3ds Max; prefix "Bip01 ", "Bip001 " or "Bip01_") Pelvis,
//              Spine3|Spine2|Spine1|Spine, Neck, Head, L UpperArm, L Forearm,
//              L Hand, L Thigh, L Calf, L Foot, R ...
//   "xsens_mvn" (MVN segment names, as in MVNX / FBX exports; MVN's BVH
//              export uses Hips / Chest.. / LeftCollar / LeftShoulder /
//              LeftElbow / LeftHip / LeftKnee / LeftAnkle: cmu_bvh) Pelvis,
//              T8|T12, Neck, Head, LeftUpperArm, LeftForeArm, LeftHand,
//              LeftUpperLeg, LeftLowerLeg, LeftFoot, Right...
//   "rokoko"   Hips, Spine4|Spine3|Spine2|Spine1, Neck, Head, LeftArm,
//              LeftForeArm, LeftHand, LeftThigh, LeftShin, LeftFoot, Right...
//   "motive"   (OptiTrack; an asset-name prefix "Skeleton1_" is removed)
//              Hip|Hips, Chest|Ab, Neck, Head, LUArm, LFArm, LHand, LThigh,
//              LShin, LFoot, R...
//   "daz"      (Daz / Poser) hip, chestUpper|chestLower|chest|abdomenUpper|
//              abdomen, neckLower|neck, head, lShldrBend|lShldr,
//              lForearmBend|lForeArm, lHand, lThighBend|lThigh, lShin, lFoot,
//              r...
// cmu_bvh also takes the old Biovision LeftUpArm / LeftLowArm / LeftLowLeg
// (LeftUpArm before LeftShoulder, which is then the clavicle).
// Names compare ignoring case and the separators ' ', '_', '-', '.'
// ("Left_Arm" = "left arm" = "LeftArm"). Where a table lists alternatives, the
// first one present that also sits below the joint already chosen for the
// canonical parent, and has a name of the table for each of its canonical
// children below it, wins (else the first present, whose children are then
// named as missing): cmu_bvh picks LeftArm over LeftShoulder because in the
// cgspeed naming LeftShoulder is the clavicle, LeftShoulder when the
// hierarchy shows it is the upper arm below LeftCollar, and Spine3 for the
// chest only where the arms part below it.
//
// When no table maps all 16 joints (or a complete one breaks the hierarchy
// rule below), a structural fallback ("generic") reads the hierarchy and the
// words of the names: after any namespace ("Char1:", "rig|"), split at
// non-alphanumerics, case changes (also before the last capital of a run:
// "LThigh" -> l thigh) and digits ("DEF-upper_arm.L.001" -> def upper arm l
// 001); a lower-case word that starts with a side and goes on with a limb
// word ("lhumerus", "rfoot", "lefthand") is two words; words every joint but
// the root shares (a prefix such as "Character1_Ctrl_") are dropped. A joint
// whose words name one side only (l|left or r|right) has that side.
//  - Twist and helper joints (named twist, roll, part, share, ik, target,
//    pole, ctrl, control, helper, end or nub) are never a hand, foot, head
//    or limb joint.
//  - Hands: the joints nearest the root named hand|wrist with a side; feet
//    alike (foot|ankle). Two candidates at the same depth are an error.
//  - Root: where the legs part; when the spine leaves beside the legs' own
//    pelvis joint, where the two meet, if that joint is named hip, hips,
//    pelvis, cog or waist (a floor joint is refused). Chest: where the arms
//    part, unless that joint is named neck (3ds Max Biped hangs the
//    clavicles on its neck): then it is the neck and its parent the chest.
//    Head: the nearest joint named head, without a side, below the chest
//    (below that neck); two at one depth are an error. Neck: the first joint
//    named neck between chest and head, else the head's parent.
//  - On the path from where the arms part to a hand, the elbow is the first
//    joint with a joint above it on the path named forearm|elbow|radius|
//    lowerarm|lowarm or arm with fore|lower|low (and not also named like an
//    upper arm), else the last joint; the upper arm is the highest joint
//    above it named upperarm|uparm|humerus or arm without fore|lower|low,
//    else the nearest joint above it. Legs alike, on the path from the root
//    to a foot: the knee named knee|shin|calf|tibia|lowerleg|lowleg or leg
//    with low|lower, then (only when none is on the path) a bare leg; the
//    hip named thigh|upleg|upperleg|femur or leg with up|upper, then the
//    nearest named hip.
// Where the names say nothing the chain's order decides (a structural
// guess: `mocapdb map` and `show` list the joints picked, and a mapping file
// overrides them). It covers e.g. Kinect, HumanIK or Biped under a
// namespace, Blender-style names (thigh.L, upper_arm.L.001),
// AdvancedSkeleton, Character Creator 4; what it cannot decide is an error
// saying what is missing or naming the joints that tie (give a mapping file).
//
// The canonical joint is the one whose *position* is at the anatomical point:
// "left_shoulder" is the upper-arm joint (shoulder socket), not the clavicle.
//
// Every mapping, built-in or user, is checked against the hierarchy: each
// canonical joint must be a proper descendant of its canonical parent's joint
// (knee below hip, wrist below elbow...). This rejects wrong guesses instead
// of producing silent nonsense.
//
// Thread-safety: pure functions.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <string_view>

#include "engine/io/motion.h"
#include "engine/skeleton/canonical.h"
#include "mocapdb/status.h"

namespace mocapdb::skeleton {

struct JointMapping {
  // Index into Motion::joints for each CanonicalJoint; all distinct, all valid.
  std::array<std::int32_t, kCanonicalJointCount> joint_index{};
  // "cmu_bvh", "cmu_asf", "bandai", "mixamo", "unreal", "biped", "xsens_mvn",
  // "rokoko", "motive", "daz", "generic" (the structural fallback) or "user".
  std::string convention;
};

// Maps `motion` with `user` when given (every named joint must exist), else
// with the first built-in table that maps all 16 joints, else by structure.
// Errors: InvalidArgument prefixed with `source_name`: why the structural
// fallback failed, then the closest table's unmapped canonical joints and the
// names tried; or the user mapping's missing joint, or the hierarchy violation.
Result<JointMapping> map_to_canonical(const io::Motion& motion, std::string_view source_name,
                                      const UserMapping* user = nullptr);

// Checks that `mapping` refers to 16 distinct valid joints of `motion` and
// respects the hierarchy rule above. Used on mappings read back from storage.
Status check_mapping(const io::Motion& motion, const JointMapping& mapping, std::string_view source_name);

}  // namespace mocapdb::skeleton
