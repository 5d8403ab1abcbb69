#include "engine/skeleton/joint_mapping.h"

#include <algorithm>
#include <cctype>
#include <initializer_list>
#include <string>
#include <vector>

namespace mocapdb::skeleton {
namespace {

// Up to seven alternative names per canonical joint, most specific first; empty
// strings end the list.
using Alternatives = std::array<std::string_view, 7>;
// A prefix the source tool puts before every joint name, removed before comparing.
enum class Prefix { kNone, kMixamo, kBiped, kAsset };
struct NameTable {
  std::string_view convention;
  Prefix prefix;
  std::array<Alternatives, kCanonicalJointCount> names;
};

// Order of the rows follows CanonicalJoint.
constexpr NameTable kTables[] = {
    {"cmu_bvh", Prefix::kNone,
     {{{"Hips"}, {"Spine4", "Spine3", "Chest2", "Spine2", "Spine1", "Chest", "Spine"}, {"Neck", "Neck1"}, {"Head"},
       {"LeftArm", "LeftUpArm", "LeftShoulder"}, {"LeftForeArm", "LeftElbow", "LeftLowArm"}, {"LeftWrist", "LeftHand"},
       {"RightArm", "RightUpArm", "RightShoulder"}, {"RightForeArm", "RightElbow", "RightLowArm"},
       {"RightWrist", "RightHand"}, {"LeftUpLeg", "LeftHip"}, {"LeftLeg", "LeftKnee", "LeftLowLeg"},
       {"LeftAnkle", "LeftFoot"}, {"RightUpLeg", "RightHip"}, {"RightLeg", "RightKnee", "RightLowLeg"},
       {"RightAnkle", "RightFoot"}}}},
    {"cmu_asf", Prefix::kNone,
     {{{"root"}, {"thorax", "upperback"}, {"upperneck", "lowerneck"}, {"head"},
       {"lhumerus"}, {"lradius"}, {"lwrist"}, {"rhumerus"}, {"rradius"}, {"rwrist"},
       {"lfemur"}, {"ltibia"}, {"lfoot"}, {"rfemur"}, {"rtibia"}, {"rfoot"}}}},
    {"bandai", Prefix::kNone,
     {{{"Hips"}, {"Chest", "Spine"}, {"Neck"}, {"Head"},
       {"UpperArm_L"}, {"LowerArm_L"}, {"Hand_L"}, {"UpperArm_R"}, {"LowerArm_R"}, {"Hand_R"},
       {"UpperLeg_L"}, {"LowerLeg_L"}, {"Foot_L"}, {"UpperLeg_R"}, {"LowerLeg_R"}, {"Foot_R"}}}},
    {"mixamo", Prefix::kMixamo,
     {{{"Hips"}, {"Spine2", "Spine1", "Spine"}, {"Neck"}, {"Head"},
       {"LeftArm"}, {"LeftForeArm"}, {"LeftHand"}, {"RightArm"}, {"RightForeArm"}, {"RightHand"},
       {"LeftUpLeg"}, {"LeftLeg"}, {"LeftFoot"}, {"RightUpLeg"}, {"RightLeg"}, {"RightFoot"}}}},
    {"unreal", Prefix::kNone,
     {{{"pelvis"}, {"spine_05", "spine_04", "spine_03", "spine_02"}, {"neck_01"}, {"head"},
       {"upperarm_l"}, {"lowerarm_l"}, {"hand_l"}, {"upperarm_r"}, {"lowerarm_r"}, {"hand_r"},
       {"thigh_l"}, {"calf_l"}, {"foot_l"}, {"thigh_r"}, {"calf_r"}, {"foot_r"}}}},
    {"biped", Prefix::kBiped,
     {{{"Pelvis"}, {"Spine3", "Spine2", "Spine1", "Spine"}, {"Neck"}, {"Head"},
       {"L UpperArm"}, {"L Forearm"}, {"L Hand"}, {"R UpperArm"}, {"R Forearm"}, {"R Hand"},
       {"L Thigh"}, {"L Calf"}, {"L Foot"}, {"R Thigh"}, {"R Calf"}, {"R Foot"}}}},
    {"xsens_mvn", Prefix::kNone,
     {{{"Pelvis"}, {"T8", "T12"}, {"Neck"}, {"Head"},
       {"LeftUpperArm"}, {"LeftForeArm"}, {"LeftHand"}, {"RightUpperArm"}, {"RightForeArm"}, {"RightHand"},
       {"LeftUpperLeg"}, {"LeftLowerLeg"}, {"LeftFoot"}, {"RightUpperLeg"}, {"RightLowerLeg"}, {"RightFoot"}}}},
    {"rokoko", Prefix::kNone,
     {{{"Hips"}, {"Spine4", "Spine3", "Spine2", "Spine1"}, {"Neck"}, {"Head"},
       {"LeftArm"}, {"LeftForeArm"}, {"LeftHand"}, {"RightArm"}, {"RightForeArm"}, {"RightHand"},
       {"LeftThigh"}, {"LeftShin"}, {"LeftFoot"}, {"RightThigh"}, {"RightShin"}, {"RightFoot"}}}},
    {"motive", Prefix::kAsset,
     {{{"Hip", "Hips"}, {"Chest", "Ab"}, {"Neck"}, {"Head"},
       {"LUArm"}, {"LFArm"}, {"LHand"}, {"RUArm"}, {"RFArm"}, {"RHand"},
       {"LThigh"}, {"LShin"}, {"LFoot"}, {"RThigh"}, {"RShin"}, {"RFoot"}}}},
    {"daz", Prefix::kNone,
     {{{"hip"}, {"chestUpper", "chestLower", "chest", "abdomenUpper", "abdomen"}, {"neckLower", "neck"}, {"head"},
       {"lShldrBend", "lShldr"}, {"lForearmBend", "lForeArm"}, {"lHand"},
       {"rShldrBend", "rShldr"}, {"rForearmBend", "rForeArm"}, {"rHand"},
       {"lThighBend", "lThigh"}, {"lShin"}, {"lFoot"}, {"rThighBend", "rThigh"}, {"rShin"}, {"rFoot"}}}},
};

// Compares names ignoring case and the separators tools disagree on
// ("Left_Arm", "left arm", "LeftArm"; "thigh.L", "thigh_l").
bool same_name(std::string_view a, std::string_view b) {
  const auto skip = [](char c) { return c == ' ' || c == '_' || c == '-' || c == '.'; };
  size_t i = 0, j = 0;
  for (;;) {
    while (i < a.size() && skip(a[i])) ++i;
    while (j < b.size() && skip(b[j])) ++j;
    if (i == a.size() || j == b.size()) return i == a.size() && j == b.size();
    if (std::tolower(static_cast<unsigned char>(a[i])) != std::tolower(static_cast<unsigned char>(b[j]))) return false;
    ++i;
    ++j;
  }
}

bool iequals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (std::tolower(static_cast<unsigned char>(a[i])) != std::tolower(static_cast<unsigned char>(b[i]))) return false;
  }
  return true;
}

// "<tool><digits><separator>Name" -> "Name"; other names unchanged. Motive:
// the asset name and '_' before each bone name. Mixamo:
// "mixamorig:Hips", "mixamorig1:Hips", "mixamorig_Hips"; 3ds Max Biped:
// "Bip01 L Thigh", "Bip001 L Thigh", "Bip01_L_Thigh" (the root "Bip01" stays).
std::string_view strip_prefix(std::string_view name, Prefix prefix) {
  if (prefix == Prefix::kNone) return name;
  if (prefix == Prefix::kAsset) {  // OptiTrack Motive: "Skeleton1_LThigh" (its own names have no '_')
    const size_t cut = name.rfind('_');
    return cut == std::string_view::npos ? name : name.substr(cut + 1);
  }
  const std::string_view tool = prefix == Prefix::kMixamo ? "mixamorig" : "Bip";
  if (name.size() <= tool.size() || !iequals(name.substr(0, tool.size()), tool)) return name;
  size_t i = tool.size();
  while (i < name.size() && std::isdigit(static_cast<unsigned char>(name[i]))) ++i;
  if (i == name.size() || (prefix == Prefix::kBiped && i == tool.size())) return name;  // Biped: "Bip" + digits
  const char c = name[i];
  const bool separator = prefix == Prefix::kMixamo ? (c == ':' || c == '_') : (c == ' ' || c == '_');
  return separator ? name.substr(i + 1) : name;
}

// Parents-first order (root 0, parent < own index) is what makes the walks
// below terminate and stay in bounds; checked before any of them.
Status check_hierarchy(const io::Motion& motion, std::string_view source_name) {
  if (motion.joints.empty()) return Status::InvalidArgument(std::string(source_name) + ": skeleton has no joints");
  for (size_t j = 0; j < motion.joints.size(); ++j) {
    const int32_t parent = motion.joints[j].parent;
    if (j == 0 ? parent != -1 : (parent < 0 || parent >= static_cast<int32_t>(j))) {
      return Status::InvalidArgument(std::string(source_name) + ": joint \"" + motion.joints[j].name +
                                     "\" has parent index " + std::to_string(parent) +
                                     ", breaking parents-first order");
    }
  }
  return Status::OK();
}

// REQUIRES: check_hierarchy passed.
bool is_descendant(const io::Motion& motion, int32_t joint, int32_t ancestor) {
  for (int32_t j = motion.joints[joint].parent; j >= 0; j = motion.joints[j].parent) {
    if (j == ancestor) return true;
  }
  return false;
}

constexpr int32_t kAmbiguous = -3;

// The joint named `name` (same_name, after prefix stripping) that sits below
// `ancestor` (or anywhere when ancestor < 0), the one nearest the root when
// others of the name lie below it (CMU's "lhand" under "Bip01 L Hand"); -1
// when none; kAmbiguous when two lie side by side (a file may repeat a name,
// e.g. a finger's under both hands: no matter unless the mapping needs it).
int32_t find_joint(const io::Motion& motion, std::string_view name, Prefix prefix, int32_t ancestor) {
  int32_t found = -1;  // parents come first: the first match is not below a later one
  for (size_t j = 0; j < motion.joints.size(); ++j) {
    if (!same_name(strip_prefix(motion.joints[j].name, prefix), name)) continue;
    if (ancestor >= 0 && !is_descendant(motion, static_cast<int32_t>(j), ancestor)) continue;
    if (found < 0) {
      found = static_cast<int32_t>(j);
    } else if (!is_descendant(motion, static_cast<int32_t>(j), found)) {
      return kAmbiguous;
    }
  }
  return found;
}

struct TableAttempt {
  JointMapping mapping;
  int mapped = 0;
  std::string unmapped;  // "left_wrist (tried Hand_L), ..."
};

// True when every canonical child of slot c has a name of the table below
// joint `at` (a spine joint above the arms' branch is not the chest).
bool children_below(const io::Motion& motion, const NameTable& table, int c, int32_t at) {
  for (int child = 0; child < kCanonicalJointCount; ++child) {
    if (child == 0 || index_of(canonical_parent(joint_at(child))) != c) continue;
    bool any = false;
    for (std::string_view name : table.names[child]) {
      if (name.empty()) break;
      if (find_joint(motion, name, table.prefix, at) >= 0) {
        any = true;
        break;
      }
    }
    if (!any) return false;
  }
  return true;
}

TableAttempt try_table(const io::Motion& motion, const NameTable& table) {
  TableAttempt attempt;
  attempt.mapping.convention = std::string(table.convention);
  for (int c = 0; c < kCanonicalJointCount; ++c) {
    const int parent_slot = index_of(canonical_parent(joint_at(c)));
    const int32_t ancestor = c == 0 ? -1 : attempt.mapping.joint_index[parent_slot];
    int32_t found = -1, first_found = -1;
    std::string tried;
    for (std::string_view name : table.names[c]) {
      if (name.empty()) break;
      tried += (tried.empty() ? "" : "|") + std::string(name);
      if (ancestor < -1) break;  // parent unmapped: nothing below it can be checked
      found = find_joint(motion, name, table.prefix, ancestor);
      if (found == kAmbiguous) tried += " (two joints of that name)";
      if (found >= 0 && first_found < 0) first_found = found;
      // The first alternative with the joints below it that the mapping
      // needs; else the first found (whose children then fail, named).
      if (found >= 0 && children_below(motion, table, c, found)) break;
      found = -1;
    }
    if (found < 0 && first_found >= 0) found = first_found;
    attempt.mapping.joint_index[c] = found >= 0 ? found : -2;
    if (found >= 0) {
      ++attempt.mapped;
    } else {
      attempt.unmapped += (attempt.unmapped.empty() ? "" : ", ") + std::string(canonical_name(joint_at(c))) +
                          " (tried " + tried + ")";
    }
  }
  return attempt;
}

// ---- The structural fallback ("generic"), tried when no table maps all 16 ----

// The lower-case words of a joint name: split at every non-alphanumeric
// character, at a lower-to-upper case change, before the last capital of a
// capital run that a lower-case letter follows ("LThigh" -> l, thigh), and
// between letters and digits ("DEF-upper_arm.L.001" -> def, upper, arm, l, 001).
std::vector<std::string> name_words(std::string_view name) {
  std::vector<std::string> words;
  std::string word;
  const auto flush = [&] {
    if (!word.empty()) words.push_back(std::move(word));
    word.clear();
  };
  const auto at = [&](size_t i) { return static_cast<unsigned char>(name[i]); };
  for (size_t i = 0; i < name.size(); ++i) {
    const unsigned char c = at(i);
    if (!std::isalnum(c)) {
      flush();
      continue;
    }
    if (!word.empty()) {
      const unsigned char prev = at(i - 1);
      const bool digit_change = (std::isdigit(c) != 0) != (std::isdigit(prev) != 0);
      const bool lower_to_upper = std::islower(prev) && std::isupper(c);
      const bool capital_run_ends =
          std::isupper(prev) && std::isupper(c) && i + 1 < name.size() && std::islower(at(i + 1));
      if (digit_change || lower_to_upper || capital_run_ends) flush();
    }
    word += static_cast<char>(std::tolower(c));
  }
  flush();
  return words;
}

// A word that starts with a side and goes on with a limb word ("lhumerus", "rfoot",
// "lefthand") becomes two words; other words stay ("leg", "radius", "lhipjoint").
std::vector<std::string> split_glued_sides(std::vector<std::string> words) {
  static constexpr std::string_view kSides[] = {"left", "right", "l", "r"};
  static constexpr std::string_view kLimbWords[] = {
      "hand",  "wrist",    "foot",  "ankle",    "toe",    "toes",     "arm",    "forearm",  "upperarm", "uparm",
      "lowerarm", "lowarm", "humerus", "radius", "ulna",  "elbow",    "shoulder", "clavicle", "collar", "leg",
      "upleg", "upperleg", "lowerleg", "lowleg", "thigh", "femur",    "tibia",  "shin",     "calf",   "knee", "hip"};
  std::vector<std::string> out;
  for (std::string& word : words) {
    bool split = false;
    for (std::string_view side : kSides) {
      if (word.size() <= side.size() || std::string_view(word).substr(0, side.size()) != side) continue;
      const std::string_view rest = std::string_view(word).substr(side.size());
      if (std::find(std::begin(kLimbWords), std::end(kLimbWords), rest) == std::end(kLimbWords)) continue;
      out.emplace_back(side);
      out.emplace_back(rest);
      split = true;
      break;
    }
    if (!split) out.push_back(std::move(word));
  }
  return out;
}

enum class Side { kNone, kLeft, kRight };

struct JointWords {
  std::vector<std::string> words;
  Side side = Side::kNone;
  bool has(std::string_view w) const { return std::find(words.begin(), words.end(), w) != words.end(); }
  bool has_any(std::initializer_list<std::string_view> ws) const {
    return std::any_of(ws.begin(), ws.end(), [this](std::string_view w) { return has(w); });
  }
  // Twist and segment joints (AdvancedSkeleton's "ShoulderPart1_L"), and
  // rig helpers beside the skeleton (IK targets, poles, controls, end joints).
  bool helper() const {
    return has_any({"twist", "roll", "part", "share", "ik", "target", "pole", "ctrl", "control", "helper", "end", "nub"});
  }
  bool hand() const { return has_any({"hand", "wrist"}) && !helper(); }
  bool foot() const { return has_any({"foot", "ankle"}) && !helper(); }
  bool lower_arm() const {
    return has_any({"forearm", "elbow", "radius", "lowerarm", "lowarm"}) ||
           (has("arm") && has_any({"fore", "lower", "low"}));
  }
  bool upper_arm() const {
    return has_any({"upperarm", "uparm", "humerus"}) || (has("arm") && !has_any({"fore", "lower", "low"}));
  }
  bool lower_leg() const {
    return has_any({"knee", "shin", "calf", "tibia", "lowerleg", "lowleg"}) ||
           (has("leg") && has_any({"low", "lower"}));
  }
  // A bare "Leg": the knee in HumanIK's naming, but the thigh where a knee or
  // shin comes after it ("L_Leg > L_Shin"): only when no lower_leg() is on the path.
  bool bare_leg() const { return has("leg") && !has_any({"up", "upper", "low", "lower"}); }
  bool no_words() const { return false; }  // no weaker tier of names (arms)
  bool thigh() const { return has_any({"thigh", "upleg", "upperleg", "femur"}) || (has("leg") && has_any({"up", "upper"})); }
  // Kinect's "HipLeft" is the thigh joint; CMU's "LHipJoint" sits above "LeftUpLeg": a weaker name than thigh().
  bool hip_word() const { return has("hip"); }
};

class StructureMapper {
 public:
  explicit StructureMapper(const io::Motion& motion) : motion_(motion) {
    const size_t n = motion.joints.size();
    words_.resize(n);
    depth_.assign(n, 0);
    for (size_t j = 0; j < n; ++j) {
      // Words of the name after its namespace ("Target:LeftHand", "rig|LeftHand").
      std::string_view name = motion.joints[j].name;
      if (const size_t cut = name.find_last_of(":|"); cut != std::string_view::npos) name.remove_prefix(cut + 1);
      words_[j].words = split_glued_sides(name_words(name));
    }
    // Words every joint but the root shares are a prefix ("Character1_Ctrl_"),
    // not a role: dropped, so that a prefix's "ctrl" makes no joint a helper.
    if (n > 2) {
      std::vector<std::string> shared = words_[1].words;
      for (size_t j = 2; j < n && !shared.empty(); ++j) {
        std::erase_if(shared, [&](const std::string& w) { return !words_[j].has(w); });
      }
      for (size_t j = 0; j < n; ++j) {
        std::erase_if(words_[j].words, [&](const std::string& w) {
          return std::find(shared.begin(), shared.end(), w) != shared.end();
        });
      }
    }
    for (size_t j = 0; j < n; ++j) {
      JointWords& w = words_[j];
      const bool left = w.has_any({"l", "left"}), right = w.has_any({"r", "right"});
      w.side = left == right ? Side::kNone : left ? Side::kLeft : Side::kRight;
      if (j > 0) depth_[j] = depth_[motion.joints[j].parent] + 1;
    }
    // Twist and helper joints never take a limb role.
    skip_.assign(n, false);
    for (size_t j = 0; j < n; ++j) skip_[j] = words_[j].helper();
  }

  // REQUIRES: check_hierarchy passed. The error says what is missing or ambiguous.
  Result<JointMapping> map() {
    JointMapping m;
    m.convention = "generic";
    using C = CanonicalJoint;
    int32_t hand[2], foot[2];
    for (int s = 0; s < 2; ++s) {
      const Side side = s == 0 ? Side::kLeft : Side::kRight;
      const std::string side_name = s == 0 ? "left" : "right";
      MOCAPDB_RETURN_IF_ERROR(shallowest([&](int32_t j) { return words_[j].side == side && words_[j].hand(); },
                                         side_name + " hand (a joint named hand or wrist, marked " + side_name + ")",
                                         &hand[s]));
      MOCAPDB_RETURN_IF_ERROR(shallowest([&](int32_t j) { return words_[j].side == side && words_[j].foot(); },
                                         side_name + " foot (a joint named foot or ankle, marked " + side_name + ")",
                                         &foot[s]));
    }
    // Root: where the legs part, or above it where the spine leaves beside
    // the legs' own pelvis joint (CC4: Hip > Pelvis > thighs, Hip > Waist > spine).
    const int32_t legs_part = common_ancestor(foot[0], foot[1]);
    const int32_t arms_part = common_ancestor(hand[0], hand[1]);
    const int32_t hips = is_descendant(motion_, arms_part, legs_part) ? legs_part : common_ancestor(legs_part, arms_part);
    if (hips != legs_part && !words_[hips].has_any({"hip", "hips", "pelvis", "cog", "waist"})) {
      return bad("the spine (towards \"" + name(arms_part) + "\") and the legs (from \"" + name(legs_part) +
                 "\") meet at \"" + name(hips) + "\", which is not named like a hip, pelvis, cog or waist joint");
    }
    if (arms_part == hips) {
      return bad("the arms and the legs part at the same joint (\"" + name(hips) + "\"): no spine between them");
    }
    // Chest: where the arms part, unless that is a neck joint (3ds Max Biped
    // hangs the clavicles on "Bip01 Neck"): then its parent.
    int32_t chest = arms_part, neck = -1;
    if (words_[arms_part].has("neck")) {
      neck = arms_part;
      chest = motion_.joints[arms_part].parent;
      if (chest == hips) return bad("the arms part at a neck joint (\"" + name(neck) + "\") right above the root");
    }
    int32_t head = -1;
    MOCAPDB_RETURN_IF_ERROR(shallowest(
        [&](int32_t j) {
          return words_[j].side == Side::kNone && words_[j].has("head") && !words_[j].helper() &&
                 is_descendant(motion_, j, neck >= 0 ? neck : chest);
        },
        "head (a joint named head, without a side, below \"" + name(neck >= 0 ? neck : chest) + "\")", &head));
    if (neck < 0) {
      const std::vector<int32_t> neck_path = between(chest, head);
      if (neck_path.empty()) {
        return bad("the arms part at \"" + name(chest) + "\", the head's parent: no joint is left for the neck");
      }
      neck = neck_path.back();
      for (int32_t j : neck_path) {
        if (words_[j].has("neck")) {
          neck = j;
          break;
        }
      }
    }
    m.joint_index[index_of(C::kRoot)] = hips;
    m.joint_index[index_of(C::kChest)] = chest;
    m.joint_index[index_of(C::kNeck)] = neck;
    m.joint_index[index_of(C::kHead)] = head;
    for (int s = 0; s < 2; ++s) {
      const char* side_name = s == 0 ? "left" : "right";
      int32_t upper = -1, lower = -1;
      MOCAPDB_RETURN_IF_ERROR(limb(between(arms_part, hand[s]), {&JointWords::upper_arm, &JointWords::no_words},
                                   {&JointWords::lower_arm, &JointWords::no_words}, std::string(side_name) + " arm",
                                   &upper, &lower));
      m.joint_index[index_of(s == 0 ? C::kLeftShoulder : C::kRightShoulder)] = upper;
      m.joint_index[index_of(s == 0 ? C::kLeftElbow : C::kRightElbow)] = lower;
      m.joint_index[index_of(s == 0 ? C::kLeftWrist : C::kRightWrist)] = hand[s];
      MOCAPDB_RETURN_IF_ERROR(limb(between(hips, foot[s]), {&JointWords::thigh, &JointWords::hip_word},
                                   {&JointWords::lower_leg, &JointWords::bare_leg}, std::string(side_name) + " leg",
                                   &upper, &lower));
      m.joint_index[index_of(s == 0 ? C::kLeftHip : C::kRightHip)] = upper;
      m.joint_index[index_of(s == 0 ? C::kLeftKnee : C::kRightKnee)] = lower;
      m.joint_index[index_of(s == 0 ? C::kLeftAnkle : C::kRightAnkle)] = foot[s];
    }
    return m;
  }

 private:
  static Status bad(std::string what) { return Status::InvalidArgument(std::move(what)); }
  const std::string& name(int32_t j) const { return motion_.joints[j].name; }

  // The joint nearest the root that `wanted` accepts; an error naming `what`
  // when there is none, or two at the same depth.
  template <typename Pred>
  Status shallowest(Pred wanted, const std::string& what, int32_t* found) const {
    int32_t best = -1, tie = -1;
    for (int32_t j = 0; j < static_cast<int32_t>(motion_.joints.size()); ++j) {
      if (!wanted(j)) continue;
      if (best < 0 || depth_[j] < depth_[best]) {
        best = j;
        tie = -1;
      } else if (depth_[j] == depth_[best] && tie < 0) {
        tie = j;
      }
    }
    if (best < 0) return bad("no " + what);
    if (tie >= 0) return bad("two joints could be the " + what + ": \"" + name(best) + "\" and \"" + name(tie) + "\"");
    *found = best;
    return Status::OK();
  }

  int32_t common_ancestor(int32_t a, int32_t b) const {
    std::vector<bool> above_a(motion_.joints.size(), false);
    for (int32_t j = a; j >= 0; j = motion_.joints[j].parent) above_a[j] = true;
    int32_t j = b;
    while (!above_a[j]) j = motion_.joints[j].parent;  // the root is above both
    return j;
  }

  // The joints strictly between `top` and its descendant `bottom`, top first.
  std::vector<int32_t> between(int32_t top, int32_t bottom) const {
    std::vector<int32_t> path;
    for (int32_t j = motion_.joints[bottom].parent; j >= 0 && j != top; j = motion_.joints[j].parent) path.push_back(j);
    std::reverse(path.begin(), path.end());
    return path;
  }

  // Picks the two joints of a limb on `path` (from where the limbs part to
  // the hand or foot, both excluded), never a twist, segment or helper joint
  // (skip_). The lower one (elbow, knee) must have such a joint above it on
  // the path: the first so named (`lower.strong`, else `lower.weak`) that is
  // not named like the upper one, else the last one. The upper one
  // (shoulder, hip) is the first above it named `upper.strong`, else the
  // nearest named `upper.weak`, else the nearest.
  using Named = bool (JointWords::*)() const;
  struct Names {
    Named strong, weak;
  };
  Status limb(const std::vector<int32_t>& path, Names upper_names, Names lower_names, const std::string& what,
              int32_t* upper, int32_t* lower) const {
    const auto solid = [&](size_t i) { return !skip_[static_cast<size_t>(path[i])]; };
    const auto named = [&](size_t i, Named how) { return solid(i) && (words_[path[i]].*how)(); };
    size_t first_solid = path.size();
    for (size_t i = 0; i < path.size() && first_solid == path.size(); ++i) {
      if (solid(i)) first_solid = i;
    }
    size_t low = path.size();
    for (Named how : {lower_names.strong, lower_names.weak}) {
      for (size_t i = first_solid + 1; i < path.size() && low == path.size(); ++i) {
        if (named(i, how) && !named(i, upper_names.strong)) low = i;
      }
    }
    for (size_t i = path.size(); low == path.size() && i-- > first_solid + 1;) {
      if (solid(i)) low = i;
    }
    if (low == path.size()) {
      return bad(what + ": fewer than two joints (besides twist, segment and helper joints) above its end joint");
    }
    size_t up = low;
    for (size_t i = 0; i < low && up == low; ++i) {
      if (named(i, upper_names.strong)) up = i;
    }
    for (size_t i = low; up == low && i-- > 0;) {
      if (named(i, upper_names.weak)) up = i;
    }
    for (size_t i = low; up == low && i-- > 0;) {
      if (solid(i)) up = i;
    }
    *upper = path[up];
    *lower = path[low];
    return Status::OK();
  }

  const io::Motion& motion_;
  std::vector<JointWords> words_;
  std::vector<int> depth_;
  std::vector<bool> skip_;  // twist, segment and helper joints: never a limb joint
};

// check_mapping's message for source name "" (the caller names the file once).
std::string without_empty_source(std::string message) {
  if (message.rfind(": ", 0) == 0) message.erase(0, 2);
  return message;
}

Result<JointMapping> map_with_user(const io::Motion& motion, std::string_view source_name, const UserMapping& user) {
  JointMapping mapping;
  mapping.convention = "user";
  for (int c = 0; c < kCanonicalJointCount; ++c) {
    const std::string& want = user.source_names[c];
    // The exact name first, nearest the root as find_joint does; then by same_name.
    int32_t found = -1;
    for (size_t j = 0; j < motion.joints.size(); ++j) {
      if (motion.joints[j].name != want) continue;
      if (found < 0) {
        found = static_cast<int32_t>(j);
      } else if (!is_descendant(motion, static_cast<int32_t>(j), found)) {
        found = kAmbiguous;
        break;
      }
    }
    if (found == -1) found = find_joint(motion, want, Prefix::kNone, -1);
    if (found == kAmbiguous)
      return Status::InvalidArgument(std::string(source_name) + ": mapping names joint \"" + want + "\" for \"" +
                                     std::string(canonical_name(joint_at(c))) +
                                     "\" but the skeleton has two joints of that name side by side");
    if (found < 0) {
      return Status::InvalidArgument(std::string(source_name) + ": mapping names joint \"" + want + "\" for \"" +
                                     std::string(canonical_name(joint_at(c))) + "\" but the skeleton has no such joint");
    }
    mapping.joint_index[c] = found;
  }
  MOCAPDB_RETURN_IF_ERROR(check_mapping(motion, mapping, source_name));
  return mapping;
}

}  // namespace

Status check_mapping(const io::Motion& motion, const JointMapping& mapping, std::string_view source_name) {
  MOCAPDB_RETURN_IF_ERROR(check_hierarchy(motion, source_name));
  const auto n = static_cast<int32_t>(motion.joints.size());
  for (int c = 0; c < kCanonicalJointCount; ++c) {
    const int32_t j = mapping.joint_index[c];
    const std::string role(canonical_name(joint_at(c)));
    if (j < 0 || j >= n) {
      return Status::InvalidArgument(std::string(source_name) + ": canonical joint " + role + " maps to joint index " +
                                     std::to_string(j) + ", skeleton has " + std::to_string(n));
    }
    for (int other = 0; other < c; ++other) {
      if (mapping.joint_index[other] == j) {
        return Status::InvalidArgument(std::string(source_name) + ": joint \"" + motion.joints[j].name +
                                       "\" mapped to both " + std::string(canonical_name(joint_at(other))) +
                                       " and " + role);
      }
    }
    if (c == 0) continue;
    const CanonicalJoint parent = canonical_parent(joint_at(c));
    const int32_t pj = mapping.joint_index[index_of(parent)];
    if (pj >= 0 && pj < n && !is_descendant(motion, j, pj)) {
      return Status::InvalidArgument(std::string(source_name) + ": " + role + " joint \"" + motion.joints[j].name +
                                     "\" is not below " + std::string(canonical_name(parent)) + " joint \"" +
                                     motion.joints[pj].name + "\" in the hierarchy");
    }
  }
  return Status::OK();
}

Result<JointMapping> map_to_canonical(const io::Motion& motion, std::string_view source_name, const UserMapping* user) {
  MOCAPDB_RETURN_IF_ERROR(check_hierarchy(motion, source_name));
  if (user) return map_with_user(motion, source_name, *user);
  TableAttempt best;
  best.mapped = -1;
  for (const NameTable& table : kTables) {
    TableAttempt attempt = try_table(motion, table);
    if (attempt.mapped == kCanonicalJointCount) {
      Status checked = check_mapping(motion, attempt.mapping, "");
      if (checked.ok()) return std::move(attempt.mapping);
      attempt.mapped = kCanonicalJointCount - 1;  // complete by name, rejected by the hierarchy
      attempt.unmapped = without_empty_source(checked.message());
    }
    if (attempt.mapped > best.mapped) best = std::move(attempt);
  }
  auto generic = StructureMapper(motion).map();
  Status reason = generic.ok() ? check_mapping(motion, *generic, "") : generic.status();
  if (reason.ok()) return std::move(*generic);
  const std::string why = without_empty_source(reason.message());
  return Status::InvalidArgument(std::string(source_name) +
                                 ": cannot map the skeleton onto the 16 canonical joints: by the hierarchy and the"
                                 " joint names' words, " + why + "; by the built-in name tables, closest is \"" +
                                 best.mapping.convention + "\", which has no joint for: " + best.unmapped +
                                 " (give a mapping file)");
}

}  // namespace mocapdb::skeleton
