// Built-in name tables, the structural fallback, the hierarchy check, user mapping files.
#include <doctest/doctest.h>

#include <algorithm>
#include <fstream>

#include "engine/skeleton/joint_mapping.h"
#include "skeleton/motion_builder.h"
#include "test_support.h"

using namespace mocapdb;
using namespace mocapdb::testing;
using skeleton::CanonicalJoint;
using skeleton::index_of;
using skeleton::map_to_canonical;

namespace {

std::string mapped_name(const io::Motion& m, const skeleton::JointMapping& map, CanonicalJoint j) {
  return m.joints[map.joint_index[index_of(j)]].name;
}

io::Motion bandai_skeleton(const char* left_hand = "Hand_L") {
  return skeleton_from({{"joint_Root", ""}, {"Hips", "joint_Root"}, {"Spine", "Hips"}, {"Chest", "Spine"},
                        {"Neck", "Chest"}, {"Head", "Neck"}, {"Shoulder_L", "Chest"}, {"UpperArm_L", "Shoulder_L"},
                        {"LowerArm_L", "UpperArm_L"}, {left_hand, "LowerArm_L"}, {"Shoulder_R", "Chest"},
                        {"UpperArm_R", "Shoulder_R"}, {"LowerArm_R", "UpperArm_R"}, {"Hand_R", "LowerArm_R"},
                        {"UpperLeg_L", "Hips"}, {"LowerLeg_L", "UpperLeg_L"}, {"Foot_L", "LowerLeg_L"},
                        {"Toes_L", "Foot_L"}, {"UpperLeg_R", "Hips"}, {"LowerLeg_R", "UpperLeg_R"},
                        {"Foot_R", "LowerLeg_R"}, {"Toes_R", "Foot_R"}});
}

}  // namespace

TEST_CASE("canonical names round-trip and parents/mirrors are consistent") {
  CHECK(skeleton::canonical_name(CanonicalJoint::kRoot) == "root");
  CHECK(skeleton::canonical_name(CanonicalJoint::kLeftShoulder) == "left_shoulder");
  CHECK(skeleton::canonical_name(CanonicalJoint::kRightAnkle) == "right_ankle");
  for (int i = 0; i < skeleton::kCanonicalJointCount; ++i) {
    const auto j = skeleton::joint_at(i);
    CHECK(skeleton::canonical_from_name(skeleton::canonical_name(j)) == j);
    CHECK(skeleton::mirror_joint(skeleton::mirror_joint(j)) == j);
    if (i > 0) CHECK(index_of(skeleton::canonical_parent(j)) < i);
  }
  CHECK_FALSE(skeleton::canonical_from_name("pelvis").has_value());
}

TEST_CASE("cmu_bvh table: the bvh11 naming (LeftCollar > LeftShoulder > LeftElbow > LeftWrist)") {
  io::Motion m = synthetic_walker({.frames = 1});
  auto map = map_to_canonical(m, "131_01.bvh");
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  CHECK(map->convention == "cmu_bvh");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftShoulder) == "LeftShoulder");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRightWrist) == "RightWrist");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftHip) == "LeftHip");
}

TEST_CASE("cmu_bvh table: the cgspeed naming where LeftShoulder is the clavicle") {
  io::Motion m = skeleton_from(
      {{"Hips", ""}, {"LowerBack", "Hips"}, {"Spine", "LowerBack"}, {"Spine1", "Spine"}, {"Neck", "Spine1"},
       {"Neck1", "Neck"}, {"Head", "Neck1"}, {"LeftShoulder", "Spine1"}, {"LeftArm", "LeftShoulder"},
       {"LeftForeArm", "LeftArm"}, {"LeftHand", "LeftForeArm"}, {"RightShoulder", "Spine1"},
       {"RightArm", "RightShoulder"}, {"RightForeArm", "RightArm"}, {"RightHand", "RightForeArm"},
       {"LHipJoint", "Hips"}, {"LeftUpLeg", "LHipJoint"}, {"LeftLeg", "LeftUpLeg"}, {"LeftFoot", "LeftLeg"},
       {"RHipJoint", "Hips"}, {"RightUpLeg", "RHipJoint"}, {"RightLeg", "RightUpLeg"}, {"RightFoot", "RightLeg"}});
  auto map = map_to_canonical(m, "cgspeed.bvh");
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  CHECK(map->convention == "cmu_bvh");
  CHECK(mapped_name(m, *map, CanonicalJoint::kChest) == "Spine1");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftShoulder) == "LeftArm");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftWrist) == "LeftHand");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftAnkle) == "LeftFoot");
}

TEST_CASE("cmu_asf table") {
  io::Motion m = skeleton_from(
      {{"root", ""}, {"lhipjoint", "root"}, {"lfemur", "lhipjoint"}, {"ltibia", "lfemur"}, {"lfoot", "ltibia"},
       {"ltoes", "lfoot"}, {"rhipjoint", "root"}, {"rfemur", "rhipjoint"}, {"rtibia", "rfemur"},
       {"rfoot", "rtibia"}, {"lowerback", "root"}, {"upperback", "lowerback"}, {"thorax", "upperback"},
       {"lowerneck", "thorax"}, {"upperneck", "lowerneck"}, {"head", "upperneck"}, {"lclavicle", "thorax"},
       {"lhumerus", "lclavicle"}, {"lradius", "lhumerus"}, {"lwrist", "lradius"}, {"lhand", "lwrist"},
       {"rclavicle", "thorax"}, {"rhumerus", "rclavicle"}, {"rradius", "rhumerus"}, {"rwrist", "rradius"}});
  auto map = map_to_canonical(m, "01.asf");
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  CHECK(map->convention == "cmu_asf");
  CHECK(mapped_name(m, *map, CanonicalJoint::kChest) == "thorax");
  CHECK(mapped_name(m, *map, CanonicalJoint::kNeck) == "upperneck");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRightKnee) == "rtibia");
}

TEST_CASE("bandai table (Unity-style _L/_R names; Hips below joint_Root is the root)") {
  io::Motion m = bandai_skeleton();
  auto map = map_to_canonical(m, "dataset-1_walk_normal_001.bvh");
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  CHECK(map->convention == "bandai");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRoot) == "Hips");
  CHECK(mapped_name(m, *map, CanonicalJoint::kChest) == "Chest");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftShoulder) == "UpperArm_L");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRightAnkle) == "Foot_R");
}

TEST_CASE("mixamo table with mixamorig:, mixamorig7: and mixamorig_ prefixes") {
  for (std::string prefix : {"mixamorig:", "mixamorig7:", "mixamorig_"}) {
    auto n = [&prefix](const char* s) { return prefix + s; };
    std::vector<std::string> names = {n("Hips"), n("Spine"), n("Spine1"), n("Spine2"), n("Neck"), n("Head"),
                                      n("LeftShoulder"), n("LeftArm"), n("LeftForeArm"), n("LeftHand"),
                                      n("RightShoulder"), n("RightArm"), n("RightForeArm"), n("RightHand"),
                                      n("LeftUpLeg"), n("LeftLeg"), n("LeftFoot"), n("RightUpLeg"), n("RightLeg"),
                                      n("RightFoot")};
    const int parents[] = {-1, 0, 1, 2, 3, 4, 3, 6, 7, 8, 3, 10, 11, 12, 0, 14, 15, 0, 17, 18};
    MotionBuilder b;
    for (size_t i = 0; i < names.size(); ++i) b.joint(names[i], parents[i], {0, 1, 0});
    b.frame({});
    io::Motion m = b.build();
    auto map = map_to_canonical(m, "mixamo.bvh");
    REQUIRE_MESSAGE(map.ok(), map.status().ToString());
    CHECK(map->convention == "mixamo");
    CHECK(mapped_name(m, *map, CanonicalJoint::kChest) == n("Spine2"));
    CHECK(mapped_name(m, *map, CanonicalJoint::kLeftShoulder) == n("LeftArm"));
  }
}

TEST_CASE("unreal table") {
  io::Motion m = skeleton_from(
      {{"root", ""}, {"pelvis", "root"}, {"spine_01", "pelvis"}, {"spine_02", "spine_01"}, {"spine_03", "spine_02"},
       {"neck_01", "spine_03"}, {"head", "neck_01"}, {"clavicle_l", "spine_03"}, {"upperarm_l", "clavicle_l"},
       {"lowerarm_l", "upperarm_l"}, {"hand_l", "lowerarm_l"}, {"clavicle_r", "spine_03"},
       {"upperarm_r", "clavicle_r"}, {"lowerarm_r", "upperarm_r"}, {"hand_r", "lowerarm_r"}, {"thigh_l", "pelvis"},
       {"calf_l", "thigh_l"}, {"foot_l", "calf_l"}, {"thigh_r", "pelvis"}, {"calf_r", "thigh_r"},
       {"foot_r", "calf_r"}});
  auto map = map_to_canonical(m, "ue.bvh");
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  CHECK(map->convention == "unreal");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRoot) == "pelvis");
  CHECK(mapped_name(m, *map, CanonicalJoint::kChest) == "spine_03");
}

TEST_CASE("chest is where the arms part on rigs with more spine joints (UE5 spine_05, MotionBuilder Spine3)") {
  {
    io::Motion m = skeleton_from(
        {{"root", ""}, {"pelvis", "root"}, {"spine_01", "pelvis"}, {"spine_02", "spine_01"}, {"spine_03", "spine_02"},
         {"spine_04", "spine_03"}, {"spine_05", "spine_04"}, {"neck_01", "spine_05"}, {"head", "neck_01"},
         {"clavicle_l", "spine_05"}, {"upperarm_l", "clavicle_l"}, {"lowerarm_l", "upperarm_l"}, {"hand_l", "lowerarm_l"},
         {"clavicle_r", "spine_05"}, {"upperarm_r", "clavicle_r"}, {"lowerarm_r", "upperarm_r"}, {"hand_r", "lowerarm_r"},
         {"thigh_l", "pelvis"}, {"calf_l", "thigh_l"}, {"foot_l", "calf_l"}, {"thigh_r", "pelvis"},
         {"calf_r", "thigh_r"}, {"foot_r", "calf_r"}});
    auto map = map_to_canonical(m, "ue5.bvh");
    REQUIRE_MESSAGE(map.ok(), map.status().ToString());
    CHECK(map->convention == "unreal");
    CHECK(mapped_name(m, *map, CanonicalJoint::kChest) == "spine_05");
  }
  {
    io::Motion m = skeleton_from(
        {{"Hips", ""}, {"Spine", "Hips"}, {"Spine1", "Spine"}, {"Spine2", "Spine1"}, {"Spine3", "Spine2"},
         {"Neck", "Spine3"}, {"Head", "Neck"}, {"LeftShoulder", "Spine3"}, {"LeftArm", "LeftShoulder"},
         {"LeftForeArm", "LeftArm"}, {"LeftHand", "LeftForeArm"}, {"RightShoulder", "Spine3"},
         {"RightArm", "RightShoulder"}, {"RightForeArm", "RightArm"}, {"RightHand", "RightForeArm"},
         {"LeftUpLeg", "Hips"}, {"LeftLeg", "LeftUpLeg"}, {"LeftFoot", "LeftLeg"}, {"RightUpLeg", "Hips"},
         {"RightLeg", "RightUpLeg"}, {"RightFoot", "RightLeg"}});
    auto map = map_to_canonical(m, "mobu.bvh");
    REQUIRE_MESSAGE(map.ok(), map.status().ToString());
    CHECK(map->convention == "cmu_bvh");
    CHECK(mapped_name(m, *map, CanonicalJoint::kChest) == "Spine3");
  }
  {  // a Spine3 above the arms' branch (shoulders on Spine2) is passed over
    io::Motion m = skeleton_from(
        {{"Hips", ""}, {"Spine", "Hips"}, {"Spine1", "Spine"}, {"Spine2", "Spine1"}, {"Spine3", "Spine2"},
         {"Neck", "Spine3"}, {"Head", "Neck"}, {"LeftShoulder", "Spine2"}, {"LeftArm", "LeftShoulder"},
         {"LeftForeArm", "LeftArm"}, {"LeftHand", "LeftForeArm"}, {"RightShoulder", "Spine2"},
         {"RightArm", "RightShoulder"}, {"RightForeArm", "RightArm"}, {"RightHand", "RightForeArm"},
         {"LeftUpLeg", "Hips"}, {"LeftLeg", "LeftUpLeg"}, {"LeftFoot", "LeftLeg"}, {"RightUpLeg", "Hips"},
         {"RightLeg", "RightUpLeg"}, {"RightFoot", "RightLeg"}});
    auto map = map_to_canonical(m, "mobu2.bvh");
    REQUIRE_MESSAGE(map.ok(), map.status().ToString());
    CHECK(map->convention == "cmu_bvh");
    CHECK(mapped_name(m, *map, CanonicalJoint::kChest) == "Spine2");
  }
}

TEST_CASE("biped table: 3ds Max names with a Bip01 / Bip001 prefix, spaces or underscores") {
  for (std::string p : {"Bip01 ", "Bip001 ", "Bip01_"}) {
    const bool underscores = p.back() == '_';
    auto n = [&](std::string s) {
      if (underscores) std::replace(s.begin(), s.end(), ' ', '_');
      return p + s;
    };
    const std::string root = p.substr(0, p.size() - 1);  // "Bip01": the root keeps the bare prefix
    std::vector<std::pair<std::string, std::string>> joints = {
        {root, ""}, {n("Pelvis"), root}, {n("Spine"), n("Pelvis")}, {n("Spine1"), n("Spine")},
        {n("Spine2"), n("Spine1")}, {n("Neck"), n("Spine2")}, {n("Head"), n("Neck")},
        {n("L Clavicle"), n("Neck")}, {n("L UpperArm"), n("L Clavicle")}, {n("L Forearm"), n("L UpperArm")},
        {n("L Hand"), n("L Forearm")}, {n("R Clavicle"), n("Neck")}, {n("R UpperArm"), n("R Clavicle")},
        {n("R Forearm"), n("R UpperArm")}, {n("R Hand"), n("R Forearm")}, {n("L Thigh"), n("Spine")},
        {n("L Calf"), n("L Thigh")}, {n("L Foot"), n("L Calf")}, {n("L Toe0"), n("L Foot")},
        {n("R Thigh"), n("Spine")}, {n("R Calf"), n("R Thigh")}, {n("R Foot"), n("R Calf")}};
    MotionBuilder b;
    for (const auto& [name, parent] : joints) b.joint(name, parent.empty() ? -1 : b.find(parent), {0, 1, 0});
    b.frame({});
    io::Motion m = b.build();
    auto map = map_to_canonical(m, "biped.bvh");
    REQUIRE_MESSAGE(map.ok(), map.status().ToString());
    CHECK(map->convention == "biped");
    CHECK(mapped_name(m, *map, CanonicalJoint::kRoot) == n("Pelvis"));
    CHECK(mapped_name(m, *map, CanonicalJoint::kChest) == n("Spine2"));
    CHECK(mapped_name(m, *map, CanonicalJoint::kLeftShoulder) == n("L UpperArm"));
    CHECK(mapped_name(m, *map, CanonicalJoint::kRightKnee) == n("R Calf"));
  }
}

TEST_CASE("xsens_mvn, rokoko, motive and daz tables") {
  {
    io::Motion m = skeleton_from(
        {{"Pelvis", ""}, {"L5", "Pelvis"}, {"L3", "L5"}, {"T12", "L3"}, {"T8", "T12"}, {"Neck", "T8"},
         {"Head", "Neck"}, {"LeftShoulder", "T8"}, {"LeftUpperArm", "LeftShoulder"}, {"LeftForearm", "LeftUpperArm"},
         {"LeftHand", "LeftForearm"}, {"RightShoulder", "T8"}, {"RightUpperArm", "RightShoulder"},
         {"RightForearm", "RightUpperArm"}, {"RightHand", "RightForearm"}, {"LeftUpperLeg", "Pelvis"},
         {"LeftLowerLeg", "LeftUpperLeg"}, {"LeftFoot", "LeftLowerLeg"}, {"RightUpperLeg", "Pelvis"},
         {"RightLowerLeg", "RightUpperLeg"}, {"RightFoot", "RightLowerLeg"}});
    auto map = map_to_canonical(m, "mvn.bvh");
    REQUIRE_MESSAGE(map.ok(), map.status().ToString());
    CHECK(map->convention == "xsens_mvn");
    CHECK(mapped_name(m, *map, CanonicalJoint::kChest) == "T8");
    CHECK(mapped_name(m, *map, CanonicalJoint::kLeftElbow) == "LeftForearm");  // case-insensitive
  }
  {
    io::Motion m = skeleton_from(
        {{"Hips", ""}, {"Spine1", "Hips"}, {"Spine2", "Spine1"}, {"Spine3", "Spine2"}, {"Spine4", "Spine3"},
         {"Neck", "Spine4"}, {"Head", "Neck"}, {"LeftShoulder", "Spine4"}, {"LeftArm", "LeftShoulder"},
         {"LeftForeArm", "LeftArm"}, {"LeftHand", "LeftForeArm"}, {"RightShoulder", "Spine4"},
         {"RightArm", "RightShoulder"}, {"RightForeArm", "RightArm"}, {"RightHand", "RightForeArm"},
         {"LeftThigh", "Hips"}, {"LeftShin", "LeftThigh"}, {"LeftFoot", "LeftShin"}, {"RightThigh", "Hips"},
         {"RightShin", "RightThigh"}, {"RightFoot", "RightShin"}});
    auto map = map_to_canonical(m, "rokoko.bvh");
    REQUIRE_MESSAGE(map.ok(), map.status().ToString());
    CHECK(map->convention == "rokoko");
    CHECK(mapped_name(m, *map, CanonicalJoint::kChest) == "Spine4");
    CHECK(mapped_name(m, *map, CanonicalJoint::kLeftKnee) == "LeftShin");
  }
  for (const char* asset : {"", "Skeleton1_", "my_take_"}) {  // Motive prefixes bones with the asset name
    auto n = [&](const char* name) { return std::string(asset) + name; };
    MotionBuilder b;
    const std::pair<const char*, const char*> bones[] = {
        {"Hip", ""}, {"Ab", "Hip"}, {"Chest", "Ab"}, {"Neck", "Chest"}, {"Head", "Neck"}, {"LShoulder", "Chest"},
        {"LUArm", "LShoulder"}, {"LFArm", "LUArm"}, {"LHand", "LFArm"}, {"RShoulder", "Chest"},
        {"RUArm", "RShoulder"}, {"RFArm", "RUArm"}, {"RHand", "RFArm"}, {"LThigh", "Hip"}, {"LShin", "LThigh"},
        {"LFoot", "LShin"}, {"RThigh", "Hip"}, {"RShin", "RThigh"}, {"RFoot", "RShin"}};
    for (const auto& [bone, parent] : bones) b.joint(n(bone), *parent ? b.find(n(parent)) : -1, {0, 1, 0});
    b.frame({});
    io::Motion m = b.build();
    auto map = map_to_canonical(m, "motive_prefixed.bvh");
    REQUIRE_MESSAGE(map.ok(), map.status().ToString());
    CHECK(map->convention == "motive");
    CHECK(mapped_name(m, *map, CanonicalJoint::kLeftWrist) == n("LHand"));
  }
  {
    io::Motion m = skeleton_from(
        {{"Hip", ""}, {"Ab", "Hip"}, {"Chest", "Ab"}, {"Neck", "Chest"}, {"Head", "Neck"}, {"LShoulder", "Chest"},
         {"LUArm", "LShoulder"}, {"LFArm", "LUArm"}, {"LHand", "LFArm"}, {"RShoulder", "Chest"},
         {"RUArm", "RShoulder"}, {"RFArm", "RUArm"}, {"RHand", "RFArm"}, {"LThigh", "Hip"}, {"LShin", "LThigh"},
         {"LFoot", "LShin"}, {"LToe", "LFoot"}, {"RThigh", "Hip"}, {"RShin", "RThigh"}, {"RFoot", "RShin"}});
    auto map = map_to_canonical(m, "motive.bvh");
    REQUIRE_MESSAGE(map.ok(), map.status().ToString());
    CHECK(map->convention == "motive");
    CHECK(mapped_name(m, *map, CanonicalJoint::kRoot) == "Hip");
    CHECK(mapped_name(m, *map, CanonicalJoint::kRightShoulder) == "RUArm");
  }
  {
    io::Motion m = skeleton_from(
        {{"hip", ""}, {"abdomen", "hip"}, {"chest", "abdomen"}, {"neck", "chest"}, {"head", "neck"},
         {"lCollar", "chest"}, {"lShldr", "lCollar"}, {"lForeArm", "lShldr"}, {"lHand", "lForeArm"},
         {"rCollar", "chest"}, {"rShldr", "rCollar"}, {"rForeArm", "rShldr"}, {"rHand", "rForeArm"},
         {"lButtock", "hip"}, {"lThigh", "lButtock"}, {"lShin", "lThigh"}, {"lFoot", "lShin"},
         {"rButtock", "hip"}, {"rThigh", "rButtock"}, {"rShin", "rThigh"}, {"rFoot", "rShin"}});
    auto map = map_to_canonical(m, "daz.bvh");
    REQUIRE_MESSAGE(map.ok(), map.status().ToString());
    CHECK(map->convention == "daz");
    CHECK(mapped_name(m, *map, CanonicalJoint::kChest) == "chest");
    CHECK(mapped_name(m, *map, CanonicalJoint::kLeftShoulder) == "lShldr");
    CHECK(mapped_name(m, *map, CanonicalJoint::kRightHip) == "rThigh");
  }
}

TEST_CASE("cmu_bvh takes the old Biovision arm and leg names, and separators in names do not matter") {
  io::Motion old = skeleton_from(
      {{"Hips", ""}, {"Chest", "Hips"}, {"Neck", "Chest"}, {"Head", "Neck"}, {"LeftCollar", "Chest"},
       {"LeftUpArm", "LeftCollar"}, {"LeftLowArm", "LeftUpArm"}, {"LeftHand", "LeftLowArm"}, {"RightCollar", "Chest"},
       {"RightUpArm", "RightCollar"}, {"RightLowArm", "RightUpArm"}, {"RightHand", "RightLowArm"},
       {"LeftUpLeg", "Hips"}, {"LeftLowLeg", "LeftUpLeg"}, {"LeftFoot", "LeftLowLeg"}, {"RightUpLeg", "Hips"},
       {"RightLowLeg", "RightUpLeg"}, {"RightFoot", "RightLowLeg"}});
  auto map = map_to_canonical(old, "biovision.bvh");
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  CHECK(map->convention == "cmu_bvh");
  CHECK(mapped_name(old, *map, CanonicalJoint::kLeftShoulder) == "LeftUpArm");
  CHECK(mapped_name(old, *map, CanonicalJoint::kLeftElbow) == "LeftLowArm");
  // With a LeftShoulder (the clavicle here) as well, the upper arm still wins.
  io::Motion both = skeleton_from(
      {{"Hips", ""}, {"Chest", "Hips"}, {"Neck", "Chest"}, {"Head", "Neck"}, {"LeftShoulder", "Chest"},
       {"LeftUpArm", "LeftShoulder"}, {"LeftLowArm", "LeftUpArm"}, {"LeftHand", "LeftLowArm"}, {"RightShoulder", "Chest"},
       {"RightUpArm", "RightShoulder"}, {"RightLowArm", "RightUpArm"}, {"RightHand", "RightLowArm"},
       {"LeftUpLeg", "Hips"}, {"LeftLowLeg", "LeftUpLeg"}, {"LeftFoot", "LeftLowLeg"}, {"RightUpLeg", "Hips"},
       {"RightLowLeg", "RightUpLeg"}, {"RightFoot", "RightLowLeg"}});
  auto both_map = map_to_canonical(both, "biovision2.bvh");
  REQUIRE_MESSAGE(both_map.ok(), both_map.status().ToString());
  CHECK(mapped_name(both, *both_map, CanonicalJoint::kLeftShoulder) == "LeftUpArm");
  CHECK(mapped_name(both, *both_map, CanonicalJoint::kRightShoulder) == "RightUpArm");
  CHECK(mapped_name(old, *map, CanonicalJoint::kRightKnee) == "RightLowLeg");

  io::Motion spaced = skeleton_from(
      {{"hips", ""}, {"spine_2", "hips"}, {"neck", "spine_2"}, {"head", "neck"}, {"Left Arm", "spine_2"},
       {"left-fore-arm", "Left Arm"}, {"Left.Hand", "left-fore-arm"}, {"Right Arm", "spine_2"},
       {"right_fore_arm", "Right Arm"}, {"RIGHT HAND", "right_fore_arm"}, {"left_up_leg", "hips"},
       {"left_leg", "left_up_leg"}, {"left_foot", "left_leg"}, {"right_up_leg", "hips"}, {"right_leg", "right_up_leg"},
       {"right_foot", "right_leg"}});
  auto loose = map_to_canonical(spaced, "spaced.bvh");
  REQUIRE_MESSAGE(loose.ok(), loose.status().ToString());
  CHECK(loose->convention == "cmu_bvh");
  CHECK(mapped_name(spaced, *loose, CanonicalJoint::kLeftElbow) == "left-fore-arm");
  CHECK(mapped_name(spaced, *loose, CanonicalJoint::kChest) == "spine_2");
}

TEST_CASE("an unmappable joint is an error naming the joint, the names tried and the file") {
  io::Motion m = bandai_skeleton("Paw_L");
  auto map = map_to_canonical(m, "odd.bvh");
  REQUIRE_FALSE(map.ok());
  const std::string msg = map.status().message();
  CHECK(map.status().IsInvalidArgument());
  CHECK(msg.find("odd.bvh") != std::string::npos);
  CHECK(msg.find("left_wrist") != std::string::npos);
  CHECK(msg.find("Hand_L") != std::string::npos);
  CHECK(msg.find("bandai") != std::string::npos);
  CHECK(msg.find("right_wrist") == std::string::npos);  // only the joints that failed
}

TEST_CASE("a name the file repeats: no matter off the mapped chain, never a guess on it") {
  // Fingers of one name under both hands (Maya's short names) map as before.
  io::Motion fingers = skeleton_from(
      {{"joint_Root", ""}, {"Hips", "joint_Root"}, {"Spine", "Hips"}, {"Chest", "Spine"}, {"Neck", "Chest"},
       {"Head", "Neck"}, {"Shoulder_L", "Chest"}, {"UpperArm_L", "Shoulder_L"}, {"LowerArm_L", "UpperArm_L"},
       {"Hand_L", "LowerArm_L"}, {"ThumbA", "Hand_L"}, {"Shoulder_R", "Chest"}, {"UpperArm_R", "Shoulder_R"},
       {"LowerArm_R", "UpperArm_R"}, {"Hand_R", "LowerArm_R"}, {"ThumbB", "Hand_R"}, {"UpperLeg_L", "Hips"},
       {"LowerLeg_L", "UpperLeg_L"}, {"Foot_L", "LowerLeg_L"}, {"Toes_L", "Foot_L"}, {"UpperLeg_R", "Hips"},
       {"LowerLeg_R", "UpperLeg_R"}, {"Foot_R", "LowerLeg_R"}, {"Toes_R", "Foot_R"}});
  for (auto& j : fingers.joints)
    if (j.name == "ThumbA" || j.name == "ThumbB") j.name = "Thumb1";
  auto map = map_to_canonical(fingers, "fingers.bvh");
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  CHECK(map->convention == "bandai");
  CHECK(mapped_name(fingers, *map, CanonicalJoint::kLeftWrist) == "Hand_L");

  // A second Foot_R below the first (a toe so named): the one nearer the root is the ankle.
  io::Motion feet = bandai_skeleton();
  std::int32_t ankle = -1;
  for (std::size_t j = 0; j < feet.joints.size(); ++j) {
    if (feet.joints[j].name == "Foot_R") ankle = static_cast<std::int32_t>(j);
    if (feet.joints[j].name == "Toes_R") feet.joints[j].name = "Foot_R";
  }
  auto feet_map = map_to_canonical(feet, "feet.bvh");
  REQUIRE_MESSAGE(feet_map.ok(), feet_map.status().ToString());
  CHECK(feet_map->convention == "bandai");
  CHECK(feet_map->joint_index[index_of(CanonicalJoint::kRightAnkle)] == ankle);
  // Two side by side below the knee: the table cannot tell the ankle and
  // leaves that slot (saying why, if nothing else maps the file).
  io::Motion twins = skeleton_from(
      {{"joint_Root", ""}, {"Hips", "joint_Root"}, {"Spine", "Hips"}, {"Chest", "Spine"}, {"Neck", "Chest"},
       {"Head", "Neck"}, {"Shoulder_L", "Chest"}, {"UpperArm_L", "Shoulder_L"}, {"LowerArm_L", "UpperArm_L"},
       {"Hand_L", "LowerArm_L"}, {"Shoulder_R", "Chest"}, {"UpperArm_R", "Shoulder_R"},
       {"LowerArm_R", "UpperArm_R"}, {"Hand_R", "LowerArm_R"}, {"UpperLeg_L", "Hips"},
       {"LowerLeg_L", "UpperLeg_L"}, {"Foot_L", "LowerLeg_L"}, {"UpperLeg_R", "Hips"},
       {"LowerLeg_R", "UpperLeg_R"}, {"Foot_R", "LowerLeg_R"}, {"FootB_R", "LowerLeg_R"}});
  for (auto& j : twins.joints)
    if (j.name == "FootB_R") j.name = "Foot_R";
  auto twins_map = map_to_canonical(twins, "twins.bvh");
  if (twins_map.ok()) {
    CHECK(twins_map->convention != "bandai");
    // Whatever mapped it did not take one of the twins on a guess between them by name.
    const std::int32_t got = twins_map->joint_index[index_of(CanonicalJoint::kRightAnkle)];
    CHECK(twins.joints[static_cast<std::size_t>(got)].name != "Foot_R");
  } else {
    CHECK(twins_map.status().message().find("two joints of that name") != std::string::npos);
  }
  // A mapping file: the nearest the root of a chain, refused for two side by side.
  const std::string mapping = R"({"root":"Hips","chest":"Chest","neck":"Neck","head":"Head",
    "left_shoulder":"UpperArm_L","left_elbow":"LowerArm_L","left_wrist":"Hand_L",
    "right_shoulder":"UpperArm_R","right_elbow":"LowerArm_R","right_wrist":"Hand_R",
    "left_hip":"UpperLeg_L","left_knee":"LowerLeg_L","left_ankle":"Foot_L",
    "right_hip":"UpperLeg_R","right_knee":"LowerLeg_R","right_ankle":"Foot_R"})";
  auto user = skeleton::parse_mapping_json(mapping, "map.json");
  REQUIRE(user.ok());
  auto by_user = map_to_canonical(feet, "feet.bvh", &*user);
  REQUIRE_MESSAGE(by_user.ok(), by_user.status().ToString());
  CHECK(by_user->joint_index[index_of(CanonicalJoint::kRightAnkle)] == ankle);
  auto twins_user = map_to_canonical(twins, "twins.bvh", &*user);
  REQUIRE_FALSE(twins_user.ok());
  CHECK(twins_user.status().message() == "twins.bvh: mapping names joint \"Foot_R\" for \"right_ankle\" but the "
                                         "skeleton has two joints of that name side by side");
  CHECK(map_to_canonical(bandai_skeleton(), "ok.bvh", &*user).ok());
}

TEST_CASE("names in the wrong place in the hierarchy are not accepted") {
  // Hand_L hangs off the chest, not below LowerArm_L: the bandai table must not take it.
  io::Motion m = skeleton_from(
      {{"Hips", ""}, {"Chest", "Hips"}, {"Neck", "Chest"}, {"Head", "Neck"}, {"UpperArm_L", "Chest"},
       {"LowerArm_L", "UpperArm_L"}, {"Hand_L", "Chest"}, {"UpperArm_R", "Chest"}, {"LowerArm_R", "UpperArm_R"},
       {"Hand_R", "LowerArm_R"}, {"UpperLeg_L", "Hips"}, {"LowerLeg_L", "UpperLeg_L"}, {"Foot_L", "LowerLeg_L"},
       {"UpperLeg_R", "Hips"}, {"LowerLeg_R", "UpperLeg_R"}, {"Foot_R", "LowerLeg_R"}});
  auto map = map_to_canonical(m, "wrong.bvh");
  REQUIRE_FALSE(map.ok());
  const std::string msg = map.status().message();
  CHECK(msg.find("left_wrist") != std::string::npos);
  CHECK(msg.find("wrong.bvh") == 0);
  CHECK(msg.find("wrong.bvh", 1) == std::string::npos);  // the file named once
}

TEST_CASE("user mapping JSON: parse, apply, and errors naming file and key") {
  const std::string good = R"({"root":"joint_Root_not_hips","chest":"Chest","neck":"Neck","head":"Head",
    "left_shoulder":"UpperArm_L","left_elbow":"LowerArm_L","left_wrist":"Paw_L",
    "right_shoulder":"UpperArm_R","right_elbow":"LowerArm_R","right_wrist":"Hand_R",
    "left_hip":"UpperLeg_L","left_knee":"LowerLeg_L","left_ankle":"Foot_L",
    "right_hip":"UpperLeg_R","right_knee":"LowerLeg_R","right_ankle":"Foot_R"})";
  auto bad_root = skeleton::parse_mapping_json(good, "map.json");
  REQUIRE_MESSAGE(bad_root.ok(), bad_root.status().ToString());
  io::Motion m = bandai_skeleton("Paw_L");
  auto missing_joint = map_to_canonical(m, "odd.bvh", &*bad_root);
  REQUIRE_FALSE(missing_joint.ok());
  CHECK(missing_joint.status().message().find("joint_Root_not_hips") != std::string::npos);
  CHECK(missing_joint.status().message().find("odd.bvh") != std::string::npos);

  std::string fixed = good;
  fixed.replace(fixed.find("joint_Root_not_hips"), 19, "Hips");
  auto user = skeleton::parse_mapping_json(fixed, "map.json");
  REQUIRE(user.ok());
  auto map = map_to_canonical(m, "odd.bvh", &*user);
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  CHECK(map->convention == "user");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftWrist) == "Paw_L");

  auto err = [](std::string_view text) { return skeleton::parse_mapping_json(text, "map.json").status().message(); };
  CHECK(err("[1,2]").find("map.json") != std::string::npos);
  CHECK(err("{\"root\": ").find("not valid JSON") != std::string::npos);
  CHECK(err(R"({"pelvis":"Hips"})").find("\"pelvis\"") != std::string::npos);
  CHECK(err(R"({"root":"Hips","root":"Hips"})").find("twice") != std::string::npos);
  CHECK(err(R"({"root":7})").find("\"root\"") != std::string::npos);
  CHECK(err(R"({"root":""})").find("\"root\"") != std::string::npos);
  const std::string partial = err(R"({"root":"Hips"})");
  CHECK(partial.find("missing") != std::string::npos);
  CHECK(partial.find("right_ankle") != std::string::npos);
  CHECK(err(R"({"root":"Hips","chest":"Hips"})").find("already used") != std::string::npos);

  // A user mapping that contradicts the hierarchy (knee above hip) is refused.
  std::string swapped = fixed;
  swapped.replace(swapped.find("\"UpperLeg_L\""), 12, "\"TMP\"");
  swapped.replace(swapped.find("\"LowerLeg_L\""), 12, "\"UpperLeg_L\"");
  swapped.replace(swapped.find("\"TMP\""), 5, "\"LowerLeg_L\"");
  auto swapped_user = skeleton::parse_mapping_json(swapped, "map.json");
  REQUIRE(swapped_user.ok());
  auto swapped_map = map_to_canonical(m, "odd.bvh", &*swapped_user);
  REQUIRE_FALSE(swapped_map.ok());
  CHECK(swapped_map.status().message().find("not below") != std::string::npos);
}

TEST_CASE("load_mapping_file reads a file and reports a missing one") {
  TempDir dir;
  {
    std::ofstream out(dir / "m.json");
    out << R"({"root":"Hips"})";
  }
  auto partial = skeleton::load_mapping_file(dir / "m.json");
  REQUIRE_FALSE(partial.ok());
  CHECK(partial.status().message().find((dir / "m.json").string()) != std::string::npos);
  CHECK(skeleton::load_mapping_file(dir / "absent.json").status().IsNotFound());
}

TEST_CASE("regression: map_to_canonical on a parent index out of range is an error, not a crash") {
  io::Motion m = synthetic_walker({.frames = 1});
  m.joints[16].parent = 37;
  auto map = map_to_canonical(m, "broken.bvh");
  REQUIRE_FALSE(map.ok());
  CHECK(map.status().message().find("broken.bvh") != std::string::npos);
  CHECK(map.status().message().find("parent index 37") != std::string::npos);
  m.joints[16].parent = 16;  // a cycle onto itself
  CHECK(map_to_canonical(m, "broken.bvh").status().IsInvalidArgument());
}

TEST_CASE("structural fallback: Kinect v2 names (HipLeft, ShoulderLeft, WristLeft) map by the hierarchy") {
  io::Motion m = skeleton_from(
      {{"SpineBase", ""}, {"SpineMid", "SpineBase"}, {"SpineShoulder", "SpineMid"}, {"Neck", "SpineShoulder"},
       {"Head", "Neck"}, {"ShoulderLeft", "SpineShoulder"}, {"ElbowLeft", "ShoulderLeft"}, {"WristLeft", "ElbowLeft"},
       {"HandLeft", "WristLeft"}, {"HandTipLeft", "HandLeft"}, {"ShoulderRight", "SpineShoulder"},
       {"ElbowRight", "ShoulderRight"}, {"WristRight", "ElbowRight"}, {"HandRight", "WristRight"},
       {"HipLeft", "SpineBase"}, {"KneeLeft", "HipLeft"}, {"AnkleLeft", "KneeLeft"}, {"FootLeft", "AnkleLeft"},
       {"HipRight", "SpineBase"}, {"KneeRight", "HipRight"}, {"AnkleRight", "KneeRight"},
       {"FootRight", "AnkleRight"}});
  auto map = map_to_canonical(m, "kinect.bvh");
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  CHECK(map->convention == "generic");
  const std::pair<CanonicalJoint, const char*> want[] = {
      {CanonicalJoint::kRoot, "SpineBase"},          {CanonicalJoint::kChest, "SpineShoulder"},
      {CanonicalJoint::kNeck, "Neck"},               {CanonicalJoint::kHead, "Head"},
      {CanonicalJoint::kLeftShoulder, "ShoulderLeft"}, {CanonicalJoint::kLeftElbow, "ElbowLeft"},
      {CanonicalJoint::kLeftWrist, "WristLeft"},     {CanonicalJoint::kRightShoulder, "ShoulderRight"},
      {CanonicalJoint::kRightElbow, "ElbowRight"},   {CanonicalJoint::kRightWrist, "WristRight"},
      {CanonicalJoint::kLeftHip, "HipLeft"},         {CanonicalJoint::kLeftKnee, "KneeLeft"},
      {CanonicalJoint::kLeftAnkle, "AnkleLeft"},     {CanonicalJoint::kRightHip, "HipRight"},
      {CanonicalJoint::kRightKnee, "KneeRight"},     {CanonicalJoint::kRightAnkle, "AnkleRight"}};
  for (const auto& [joint, name] : want) CHECK_MESSAGE(mapped_name(m, *map, joint) == name, name);
}

TEST_CASE("structural fallback: HumanIK names under a namespace, with roll bones and fingers beside the chain") {
  io::Motion m = skeleton_from(
      {{"Char1:Reference", ""}, {"Char1:Hips", "Char1:Reference"}, {"Char1:Spine", "Char1:Hips"},
       {"Char1:Spine1", "Char1:Spine"}, {"Char1:Spine2", "Char1:Spine1"}, {"Char1:Neck", "Char1:Spine2"},
       {"Char1:Neck1", "Char1:Neck"}, {"Char1:Head", "Char1:Neck1"}, {"Char1:HeadTop_End", "Char1:Head"},
       {"Char1:LeftShoulder", "Char1:Spine2"}, {"Char1:LeftArm", "Char1:LeftShoulder"},
       {"Char1:LeftArmRoll", "Char1:LeftArm"}, {"Char1:LeftForeArm", "Char1:LeftArm"},
       {"Char1:LeftForeArmRoll", "Char1:LeftForeArm"}, {"Char1:LeftHand", "Char1:LeftForeArm"},
       {"Char1:LeftHandIndex1", "Char1:LeftHand"}, {"Char1:RightShoulder", "Char1:Spine2"},
       {"Char1:RightArm", "Char1:RightShoulder"}, {"Char1:RightForeArm", "Char1:RightArm"},
       {"Char1:RightHand", "Char1:RightForeArm"}, {"Char1:LeftUpLeg", "Char1:Hips"},
       {"Char1:LeftLeg", "Char1:LeftUpLeg"}, {"Char1:LeftFoot", "Char1:LeftLeg"},
       {"Char1:LeftToeBase", "Char1:LeftFoot"}, {"Char1:RightUpLeg", "Char1:Hips"},
       {"Char1:RightLeg", "Char1:RightUpLeg"}, {"Char1:RightFoot", "Char1:RightLeg"}});
  auto map = map_to_canonical(m, "hik.bvh");
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  CHECK(map->convention == "generic");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRoot) == "Char1:Hips");
  CHECK(mapped_name(m, *map, CanonicalJoint::kChest) == "Char1:Spine2");
  CHECK(mapped_name(m, *map, CanonicalJoint::kNeck) == "Char1:Neck");
  CHECK(mapped_name(m, *map, CanonicalJoint::kHead) == "Char1:Head");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftShoulder) == "Char1:LeftArm");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftElbow) == "Char1:LeftForeArm");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftWrist) == "Char1:LeftHand");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRightShoulder) == "Char1:RightArm");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftHip) == "Char1:LeftUpLeg");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftKnee) == "Char1:LeftLeg");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRightAnkle) == "Char1:RightFoot");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRightElbow) == "Char1:RightForeArm");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRightWrist) == "Char1:RightHand");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftAnkle) == "Char1:LeftFoot");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRightKnee) == "Char1:RightLeg");
}

TEST_CASE("structural fallback: Blender deform bones with twist segments in the chain (thigh.L, thigh.L.001)") {
  io::Motion m = skeleton_from(
      {{"DEF-spine", ""}, {"DEF-spine.001", "DEF-spine"}, {"DEF-spine.002", "DEF-spine.001"},
       {"DEF-spine.003", "DEF-spine.002"}, {"DEF-neck", "DEF-spine.003"}, {"DEF-head", "DEF-neck"},
       {"DEF-shoulder.L", "DEF-spine.003"}, {"DEF-upper_arm.L", "DEF-shoulder.L"},
       {"DEF-upper_arm.L.001", "DEF-upper_arm.L"}, {"DEF-forearm.L", "DEF-upper_arm.L.001"},
       {"DEF-forearm.L.001", "DEF-forearm.L"}, {"DEF-hand.L", "DEF-forearm.L.001"},
       {"DEF-shoulder.R", "DEF-spine.003"}, {"DEF-upper_arm.R", "DEF-shoulder.R"},
       {"DEF-upper_arm.R.001", "DEF-upper_arm.R"}, {"DEF-forearm.R", "DEF-upper_arm.R.001"},
       {"DEF-forearm.R.001", "DEF-forearm.R"}, {"DEF-hand.R", "DEF-forearm.R.001"}, {"DEF-thigh.L", "DEF-spine"},
       {"DEF-thigh.L.001", "DEF-thigh.L"}, {"DEF-shin.L", "DEF-thigh.L.001"}, {"DEF-shin.L.001", "DEF-shin.L"},
       {"DEF-foot.L", "DEF-shin.L.001"}, {"DEF-thigh.R", "DEF-spine"}, {"DEF-thigh.R.001", "DEF-thigh.R"},
       {"DEF-shin.R", "DEF-thigh.R.001"}, {"DEF-shin.R.001", "DEF-shin.R"}, {"DEF-foot.R", "DEF-shin.R.001"}});
  auto map = map_to_canonical(m, "rigify.bvh");
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  CHECK(map->convention == "generic");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRoot) == "DEF-spine");
  CHECK(mapped_name(m, *map, CanonicalJoint::kChest) == "DEF-spine.003");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftShoulder) == "DEF-upper_arm.L");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftElbow) == "DEF-forearm.L");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftWrist) == "DEF-hand.L");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRightHip) == "DEF-thigh.R");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRightKnee) == "DEF-shin.R");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRightAnkle) == "DEF-foot.R");
}

TEST_CASE("structural fallback: the chain's own order decides where names say nothing, twist joints skipped") {
  // Only the ends carry words; "Bone*" joints are placed by the hierarchy.
  io::Motion m = skeleton_from(
      {{"Root", ""}, {"Torso", "Root"}, {"NeckBase", "Torso"}, {"Head", "NeckBase"}, {"Bone_L1", "Torso"},
       {"Bone_L2", "Bone_L1"}, {"Bone_L2_Twist", "Bone_L2"}, {"L_Wrist", "Bone_L2_Twist"}, {"Bone_R1", "Torso"},
       {"Bone_R2", "Bone_R1"}, {"R_Wrist", "Bone_R2"}, {"Leg_L1", "Root"}, {"Leg_L2", "Leg_L1"},
       {"L_Ankle", "Leg_L2"}, {"Leg_R1", "Root"}, {"Leg_R2", "Leg_R1"}, {"R_Ankle", "Leg_R2"}});
  auto map = map_to_canonical(m, "plain.bvh");
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  CHECK(map->convention == "generic");
  CHECK(mapped_name(m, *map, CanonicalJoint::kNeck) == "NeckBase");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftShoulder) == "Bone_L1");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftElbow) == "Bone_L2");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRightElbow) == "Bone_R2");
  // "Leg" alone reads as the lower leg, but the knee needs a joint above it: the second is the knee.
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftHip) == "Leg_L1");
  CHECK(mapped_name(m, *map, CanonicalJoint::kLeftKnee) == "Leg_L2");
  CHECK(mapped_name(m, *map, CanonicalJoint::kRightAnkle) == "R_Ankle");
}

TEST_CASE("structural fallback: what it cannot decide is an error naming the joints, never a guess") {
  SUBCASE("no side marks on the hands") {
    io::Motion m = skeleton_from({{"Hips", ""}, {"Chest", "Hips"}, {"Neck", "Chest"}, {"Head", "Neck"},
                                  {"ArmA", "Chest"}, {"ForeArmA", "ArmA"}, {"HandA", "ForeArmA"}, {"ArmB", "Chest"},
                                  {"ForeArmB", "ArmB"}, {"HandB", "ForeArmB"}, {"UpLeg_L", "Hips"},
                                  {"Leg_L", "UpLeg_L"}, {"Foot_L", "Leg_L"}, {"UpLeg_R", "Hips"},
                                  {"Leg_R", "UpLeg_R"}, {"Foot_R", "Leg_R"}});
    auto map = map_to_canonical(m, "nosides.bvh");
    REQUIRE_FALSE(map.ok());
    const std::string msg = map.status().message();
    CHECK(msg.find("nosides.bvh") != std::string::npos);
    CHECK(msg.find("no left hand") != std::string::npos);
    CHECK(msg.find("give a mapping file") != std::string::npos);
  }
  SUBCASE("two joints at the same depth could be the hand") {
    io::Motion m = skeleton_from({{"Hips", ""}, {"Chest", "Hips"}, {"Neck", "Chest"}, {"Head", "Neck"},
                                  {"Arm_L", "Chest"}, {"ForeArm_L", "Arm_L"}, {"Hand_L", "ForeArm_L"},
                                  {"HandProp_L", "ForeArm_L"}, {"Arm_R", "Chest"}, {"ForeArm_R", "Arm_R"},
                                  {"Hand_R", "ForeArm_R"}, {"UpLeg_L", "Hips"}, {"Leg_L", "UpLeg_L"},
                                  {"Foot_L", "Leg_L"}, {"UpLeg_R", "Hips"}, {"Leg_R", "UpLeg_R"},
                                  {"Foot_R", "Leg_R"}});
    auto map = map_to_canonical(m, "twohands.bvh");
    REQUIRE_FALSE(map.ok());
    CHECK(map.status().message().find("\"Hand_L\" and \"HandProp_L\"") != std::string::npos);
  }
  SUBCASE("a head straight on the chest has no neck") {
    io::Motion m = skeleton_from({{"Hips", ""}, {"Chest", "Hips"}, {"Head", "Chest"}, {"Arm_L", "Chest"},
                                  {"ForeArm_L", "Arm_L"}, {"Hand_L", "ForeArm_L"}, {"Arm_R", "Chest"},
                                  {"ForeArm_R", "Arm_R"}, {"Hand_R", "ForeArm_R"}, {"UpLeg_L", "Hips"},
                                  {"Leg_L", "UpLeg_L"}, {"Foot_L", "Leg_L"}, {"UpLeg_R", "Hips"},
                                  {"Leg_R", "UpLeg_R"}, {"Foot_R", "Leg_R"}});
    auto map = map_to_canonical(m, "noneck.bvh");
    REQUIRE_FALSE(map.ok());
    CHECK(map.status().message().find("the arms part at \"Chest\", the head's parent: no joint is left for the neck") !=
          std::string::npos);
  }
  SUBCASE("an arm of one joint above the hand") {
    io::Motion m = skeleton_from({{"Hips", ""}, {"Chest", "Hips"}, {"Neck", "Chest"}, {"Head", "Neck"},
                                  {"Arm_L", "Chest"}, {"Hand_L", "Arm_L"}, {"Arm_R", "Chest"},
                                  {"ForeArm_R", "Arm_R"}, {"Hand_R", "ForeArm_R"}, {"UpLeg_L", "Hips"},
                                  {"Leg_L", "UpLeg_L"}, {"Foot_L", "Leg_L"}, {"UpLeg_R", "Hips"},
                                  {"Leg_R", "UpLeg_R"}, {"Foot_R", "Leg_R"}});
    auto map = map_to_canonical(m, "shortarm.bvh");
    REQUIRE_FALSE(map.ok());
    CHECK(map.status().message().find("left arm: fewer than two joints") != std::string::npos);
  }
  SUBCASE("the only head candidate is an end joint") {
    io::Motion m = skeleton_from({{"Hips", ""}, {"Chest", "Hips"}, {"Neck", "Chest"}, {"Skull", "Neck"},
                                  {"HeadTop_End", "Skull"}, {"Arm_L", "Chest"}, {"ForeArm_L", "Arm_L"},
                                  {"Hand_L", "ForeArm_L"}, {"Arm_R", "Chest"}, {"ForeArm_R", "Arm_R"},
                                  {"Hand_R", "ForeArm_R"}, {"UpLeg_L", "Hips"}, {"Leg_L", "UpLeg_L"},
                                  {"Foot_L", "Leg_L"}, {"UpLeg_R", "Hips"}, {"Leg_R", "UpLeg_R"},
                                  {"Foot_R", "Leg_R"}});
    auto map = map_to_canonical(m, "endhead.bvh");
    REQUIRE_FALSE(map.ok());
    CHECK(map.status().message().find("no head (a joint named head") != std::string::npos);
  }
  SUBCASE("arms parting at a neck joint right above the root") {
    io::Motion m = skeleton_from({{"Hips", ""}, {"Neck", "Hips"}, {"Head", "Neck"}, {"Arm_L", "Neck"},
                                  {"ForeArm_L", "Arm_L"}, {"Hand_L", "ForeArm_L"}, {"Arm_R", "Neck"},
                                  {"ForeArm_R", "Arm_R"}, {"Hand_R", "ForeArm_R"}, {"UpLeg_L", "Hips"},
                                  {"Leg_L", "UpLeg_L"}, {"Foot_L", "Leg_L"}, {"UpLeg_R", "Hips"},
                                  {"Leg_R", "UpLeg_R"}, {"Foot_R", "Leg_R"}});
    auto map = map_to_canonical(m, "neckroot.bvh");
    REQUIRE_FALSE(map.ok());
    CHECK(map.status().message().find("the arms part at a neck joint (\"Neck\") right above the root") !=
          std::string::npos);
  }
  SUBCASE("spine and legs meeting only at a floor joint") {
    io::Motion m = skeleton_from({{"Armature", ""}, {"pelvis", "Armature"}, {"spine", "Armature"},
                                  {"chest", "spine"}, {"neck", "chest"}, {"head", "neck"}, {"arm.L", "chest"},
                                  {"forearm.L", "arm.L"}, {"hand.L", "forearm.L"}, {"arm.R", "chest"},
                                  {"forearm.R", "arm.R"}, {"hand.R", "forearm.R"}, {"thigh.L", "pelvis"},
                                  {"shin.L", "thigh.L"}, {"foot.L", "shin.L"}, {"thigh.R", "pelvis"},
                                  {"shin.R", "thigh.R"}, {"foot.R", "shin.R"}});
    auto map = map_to_canonical(m, "armature.bvh");
    REQUIRE_FALSE(map.ok());
    CHECK(map.status().message().find("meet at \"Armature\", which is not named like a hip") != std::string::npos);
  }
  SUBCASE("arms that branch off the hips") {
    io::Motion m = skeleton_from({{"Hips", ""}, {"Chest", "Hips"}, {"Neck", "Chest"}, {"Head", "Neck"},
                                  {"Arm_L", "Hips"}, {"ForeArm_L", "Arm_L"}, {"Hand_L", "ForeArm_L"},
                                  {"Arm_R", "Hips"}, {"ForeArm_R", "Arm_R"}, {"Hand_R", "ForeArm_R"},
                                  {"UpLeg_L", "Hips"}, {"Leg_L", "UpLeg_L"}, {"Foot_L", "Leg_L"},
                                  {"UpLeg_R", "Hips"}, {"Leg_R", "UpLeg_R"}, {"Foot_R", "Leg_R"}});
    auto map = map_to_canonical(m, "flat.bvh");
    REQUIRE_FALSE(map.ok());
    CHECK(map.status().message().find("the arms and the legs part at the same joint (\"Hips\")") != std::string::npos);
  }
}

namespace {

// Maps `m` by structure (no table may match it) and checks the joint picked
// for each listed canonical joint.
void check_generic(const io::Motion& m, std::initializer_list<std::pair<CanonicalJoint, const char*>> want) {
  auto map = map_to_canonical(m, "rig.bvh");
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  CHECK(map->convention == "generic");
  for (const auto& [joint, name] : want) {
    CHECK_MESSAGE(mapped_name(m, *map, joint) == name, skeleton::canonical_name(joint) << " should be " << name);
  }
}

}  // namespace

TEST_CASE("structural fallback: AdvancedSkeleton's segment joints (ShoulderPart1_L) are never the limb joint") {
  io::Motion m = skeleton_from(
      {{"Root_M", ""}, {"Spine1_M", "Root_M"}, {"Spine2_M", "Spine1_M"}, {"Chest_M", "Spine2_M"},
       {"Neck_M", "Chest_M"}, {"NeckPart1_M", "Neck_M"}, {"Head_M", "NeckPart1_M"},
       {"Scapula_L", "Chest_M"}, {"Shoulder_L", "Scapula_L"}, {"ShoulderPart1_L", "Shoulder_L"},
       {"ShoulderPart2_L", "ShoulderPart1_L"}, {"Elbow_L", "ShoulderPart2_L"}, {"ElbowPart1_L", "Elbow_L"},
       {"Wrist_L", "ElbowPart1_L"}, {"Scapula_R", "Chest_M"}, {"Shoulder_R", "Scapula_R"},
       {"ShoulderPart1_R", "Shoulder_R"}, {"Elbow_R", "ShoulderPart1_R"}, {"Wrist_R", "Elbow_R"},
       {"Hip_L", "Root_M"}, {"HipPart1_L", "Hip_L"}, {"HipPart2_L", "HipPart1_L"}, {"Knee_L", "HipPart2_L"},
       {"KneePart1_L", "Knee_L"}, {"Ankle_L", "KneePart1_L"}, {"Toes_L", "Ankle_L"}, {"Hip_R", "Root_M"},
       {"HipPart1_R", "Hip_R"}, {"Knee_R", "HipPart1_R"}, {"Ankle_R", "Knee_R"}});
  check_generic(m, {{CanonicalJoint::kRoot, "Root_M"},
                    {CanonicalJoint::kChest, "Chest_M"},
                    {CanonicalJoint::kNeck, "Neck_M"},
                    {CanonicalJoint::kLeftShoulder, "Shoulder_L"},
                    {CanonicalJoint::kLeftElbow, "Elbow_L"},
                    {CanonicalJoint::kLeftWrist, "Wrist_L"},
                    {CanonicalJoint::kRightShoulder, "Shoulder_R"},
                    {CanonicalJoint::kLeftHip, "Hip_L"},
                    {CanonicalJoint::kLeftKnee, "Knee_L"},
                    {CanonicalJoint::kLeftAnkle, "Ankle_L"},
                    {CanonicalJoint::kRightHip, "Hip_R"}});
}

TEST_CASE("structural fallback: 3ds Max Biped under a namespace, the clavicles on the neck, maps as the biped table") {
  for (bool two_necks : {false, true}) {
    CAPTURE(two_necks);
    const char* head_parent = two_necks ? "X:Bip01 Neck1" : "X:Bip01 Neck";
    io::Motion m = skeleton_from(
        {{"X:Bip01", ""}, {"X:Bip01 Pelvis", "X:Bip01"}, {"X:Bip01 Spine", "X:Bip01 Pelvis"},
         {"X:Bip01 Spine1", "X:Bip01 Spine"}, {"X:Bip01 Spine2", "X:Bip01 Spine1"}, {"X:Bip01 Neck", "X:Bip01 Spine2"},
         {"X:Bip01 Neck1", "X:Bip01 Neck"}, {"X:Bip01 Head", head_parent}, {"X:Bip01 L Clavicle", "X:Bip01 Neck"},
         {"X:Bip01 L UpperArm", "X:Bip01 L Clavicle"}, {"X:Bip01 L Forearm", "X:Bip01 L UpperArm"},
         {"X:Bip01 L Hand", "X:Bip01 L Forearm"}, {"X:Bip01 R Clavicle", "X:Bip01 Neck"},
         {"X:Bip01 R UpperArm", "X:Bip01 R Clavicle"}, {"X:Bip01 R Forearm", "X:Bip01 R UpperArm"},
         {"X:Bip01 R Hand", "X:Bip01 R Forearm"}, {"X:Bip01 L Thigh", "X:Bip01 Pelvis"},
         {"X:Bip01 L Calf", "X:Bip01 L Thigh"}, {"X:Bip01 L Foot", "X:Bip01 L Calf"},
         {"X:Bip01 R Thigh", "X:Bip01 Pelvis"}, {"X:Bip01 R Calf", "X:Bip01 R Thigh"},
         {"X:Bip01 R Foot", "X:Bip01 R Calf"}});
    check_generic(m, {{CanonicalJoint::kRoot, "X:Bip01 Pelvis"},
                      {CanonicalJoint::kChest, "X:Bip01 Spine2"},
                      {CanonicalJoint::kNeck, "X:Bip01 Neck"},
                      {CanonicalJoint::kHead, "X:Bip01 Head"},
                      {CanonicalJoint::kLeftShoulder, "X:Bip01 L UpperArm"},
                      {CanonicalJoint::kRightElbow, "X:Bip01 R Forearm"},
                      {CanonicalJoint::kLeftHip, "X:Bip01 L Thigh"}});
  }
}

TEST_CASE("structural fallback: a bare Leg above a shin is the thigh; twist, IK and both-sided joints are passed over") {
  // Pelvis > Leg > Shin: "Leg" is the thigh here (a shin follows it).
  // L_WristTwist sits in the chain above the hand; ik_hand_l / ik_foot_l
  // hang off the root nearer than the real ones; HandLeftRight names both
  // sides; R_ArmRoll sits between the upper arm and the elbow; Offset_R
  // between the hip and the knee (the joint named hip wins).
  io::Motion m = skeleton_from(
      {{"SK:root", ""}, {"SK:ik_hand_l", "SK:root"}, {"SK:ik_foot_l", "SK:root"}, {"SK:Hips", "SK:root"},
       {"SK:Spine", "SK:Hips"}, {"SK:Chest", "SK:Spine"}, {"SK:HandLeftRight", "SK:Chest"}, {"SK:Neck", "SK:Chest"},
       {"SK:Head", "SK:Neck"}, {"SK:L_Clav", "SK:Chest"}, {"SK:L_Arm", "SK:L_Clav"}, {"SK:L_Forearm", "SK:L_Arm"},
       {"SK:L_WristTwist", "SK:L_Forearm"}, {"SK:L_Hand", "SK:L_WristTwist"}, {"SK:R_Clav", "SK:Chest"},
       {"SK:R_Bone", "SK:R_Clav"}, {"SK:R_ArmRoll", "SK:R_Bone"}, {"SK:R_Elbow", "SK:R_ArmRoll"},
       {"SK:R_Hand", "SK:R_Elbow"}, {"SK:L_Pelvis", "SK:Hips"}, {"SK:L_Leg", "SK:L_Pelvis"},
       {"SK:L_Shin", "SK:L_Leg"}, {"SK:L_Foot", "SK:L_Shin"}, {"SK:Hip_R", "SK:Hips"}, {"SK:Offset_R", "SK:Hip_R"},
       {"SK:Knee_R", "SK:Offset_R"}, {"SK:Foot_R", "SK:Knee_R"}});
  check_generic(m, {{CanonicalJoint::kRoot, "SK:Hips"},
                    {CanonicalJoint::kLeftWrist, "SK:L_Hand"},
                    {CanonicalJoint::kLeftElbow, "SK:L_Forearm"},
                    {CanonicalJoint::kLeftShoulder, "SK:L_Arm"},
                    {CanonicalJoint::kRightShoulder, "SK:R_Bone"},
                    {CanonicalJoint::kRightElbow, "SK:R_Elbow"},
                    {CanonicalJoint::kLeftHip, "SK:L_Leg"},
                    {CanonicalJoint::kLeftKnee, "SK:L_Shin"},
                    {CanonicalJoint::kLeftAnkle, "SK:L_Foot"},
                    {CanonicalJoint::kRightHip, "SK:Hip_R"},
                    {CanonicalJoint::kRightKnee, "SK:Knee_R"}});
}

TEST_CASE("structural fallback: legs on a pelvis joint beside the spine (CC4: Hip > Pelvis > thighs, Hip > Waist)") {
  io::Motion m = skeleton_from(
      {{"CC_Base_BoneRoot", ""}, {"CC_Base_Hip", "CC_Base_BoneRoot"}, {"CC_Base_Pelvis", "CC_Base_Hip"},
       {"CC_Base_L_Thigh", "CC_Base_Pelvis"}, {"CC_Base_L_Calf", "CC_Base_L_Thigh"},
       {"CC_Base_L_Foot", "CC_Base_L_Calf"}, {"CC_Base_R_Thigh", "CC_Base_Pelvis"},
       {"CC_Base_R_Calf", "CC_Base_R_Thigh"}, {"CC_Base_R_Foot", "CC_Base_R_Calf"}, {"CC_Base_Waist", "CC_Base_Hip"},
       {"CC_Base_Spine01", "CC_Base_Waist"}, {"CC_Base_Spine02", "CC_Base_Spine01"},
       {"CC_Base_NeckTwist01", "CC_Base_Spine02"}, {"CC_Base_NeckTwist02", "CC_Base_NeckTwist01"},
       {"CC_Base_Head", "CC_Base_NeckTwist02"}, {"CC_Base_L_Clavicle", "CC_Base_Spine02"},
       {"CC_Base_L_Upperarm", "CC_Base_L_Clavicle"}, {"CC_Base_L_UpperarmTwist01", "CC_Base_L_Upperarm"},
       {"CC_Base_L_Forearm", "CC_Base_L_Upperarm"}, {"CC_Base_L_Hand", "CC_Base_L_Forearm"},
       {"CC_Base_R_Clavicle", "CC_Base_Spine02"}, {"CC_Base_R_Upperarm", "CC_Base_R_Clavicle"},
       {"CC_Base_R_Forearm", "CC_Base_R_Upperarm"}, {"CC_Base_R_Hand", "CC_Base_R_Forearm"}});
  check_generic(m, {{CanonicalJoint::kRoot, "CC_Base_Hip"},
                    {CanonicalJoint::kChest, "CC_Base_Spine02"},
                    {CanonicalJoint::kNeck, "CC_Base_NeckTwist01"},
                    {CanonicalJoint::kLeftShoulder, "CC_Base_L_Upperarm"},
                    {CanonicalJoint::kLeftElbow, "CC_Base_L_Forearm"},
                    {CanonicalJoint::kLeftHip, "CC_Base_L_Thigh"},
                    {CanonicalJoint::kRightKnee, "CC_Base_R_Calf"}});
}

TEST_CASE("structural fallback: numbered chains, helper words in a namespace or prefix, a bare Leg above an unnamed joint") {
  SUBCASE("Blender's extrude names (Bone.L > Bone.L.001 > Bone.L.002): the chain's order decides") {
    io::Motion m = skeleton_from(
        {{"hips", ""}, {"spine", "hips"}, {"chest", "spine"}, {"neck", "chest"}, {"head", "neck"},
         {"Bone.L", "chest"}, {"Bone.L.001", "Bone.L"}, {"Bone.L.002", "Bone.L.001"}, {"hand.L", "Bone.L.002"},
         {"Bone.R", "chest"}, {"Bone.R.001", "Bone.R"}, {"Bone.R.002", "Bone.R.001"}, {"hand.R", "Bone.R.002"},
         {"thigh.L", "hips"}, {"shin.L", "thigh.L"}, {"foot.L", "shin.L"}, {"thigh.R", "hips"},
         {"shin.R", "thigh.R"}, {"foot.R", "shin.R"}});
    check_generic(m, {{CanonicalJoint::kLeftShoulder, "Bone.L.001"},
                      {CanonicalJoint::kLeftElbow, "Bone.L.002"},
                      {CanonicalJoint::kRightShoulder, "Bone.R.001"}});
  }
  SUBCASE("a namespace or a prefix every joint shares may hold helper words (Target:, Character1_Ctrl_)") {
    for (const std::string prefix : {"Target:", "IK|", "Character1_Ctrl_"}) {
      CAPTURE(prefix);
      const std::pair<std::string, std::string> joints[] = {
          {"Hips", ""},          {"Spine", "Hips"},          {"Spine1", "Spine"},        {"Neck", "Spine1"},
          {"Head", "Neck"},      {"LeftShoulder", "Spine1"}, {"LeftArm", "LeftShoulder"}, {"LeftForeArm", "LeftArm"},
          {"LeftHand", "LeftForeArm"}, {"RightShoulder", "Spine1"}, {"RightArm", "RightShoulder"},
          {"RightForeArm", "RightArm"}, {"RightHand", "RightForeArm"}, {"LeftUpLeg", "Hips"},
          {"LeftLeg", "LeftUpLeg"}, {"LeftFoot", "LeftLeg"},  {"RightUpLeg", "Hips"},     {"RightLeg", "RightUpLeg"},
          {"RightFoot", "RightLeg"}};
      MotionBuilder b;
      for (const auto& [joint, parent] : joints)
        b.joint(prefix + joint, parent.empty() ? -1 : b.find(prefix + parent), {0, parent.empty() ? 0.0 : 1.0, 0});
      b.frame({});
      const io::Motion m = b.build();
      check_generic(m, {{CanonicalJoint::kRoot, (prefix + "Hips").c_str()},
                        {CanonicalJoint::kChest, (prefix + "Spine1").c_str()},
                        {CanonicalJoint::kLeftShoulder, (prefix + "LeftArm").c_str()},
                        {CanonicalJoint::kLeftWrist, (prefix + "LeftHand").c_str()},
                        {CanonicalJoint::kRightKnee, (prefix + "RightLeg").c_str()},
                        {CanonicalJoint::kRightAnkle, (prefix + "RightFoot").c_str()}});
    }
  }
  SUBCASE("a bare Leg is the knee when only an unnamed joint follows it") {
    io::Motion m = skeleton_from(
        {{"Hips", ""}, {"Chest", "Hips"}, {"Neck", "Chest"}, {"Head", "Neck"}, {"Arm_L", "Chest"},
         {"ForeArm_L", "Arm_L"}, {"Hand_L", "ForeArm_L"}, {"Arm_R", "Chest"}, {"ForeArm_R", "Arm_R"},
         {"Hand_R", "ForeArm_R"}, {"UpLeg_L", "Hips"}, {"Leg_L", "UpLeg_L"}, {"Offset_L", "Leg_L"},
         {"Foot_L", "Offset_L"}, {"UpLeg_R", "Hips"}, {"Leg_R", "UpLeg_R"}, {"Foot_R", "Leg_R"}});
    check_generic(m, {{CanonicalJoint::kLeftHip, "UpLeg_L"}, {CanonicalJoint::kLeftKnee, "Leg_L"}});
  }
}
