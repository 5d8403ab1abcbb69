#include "engine/skeleton/canonical.h"

#include <fstream>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

namespace mocapdb::skeleton {
namespace {

constexpr std::array<std::string_view, kCanonicalJointCount> kNames = {
    "root",          "chest",          "neck",        "head",
    "left_shoulder", "left_elbow",     "left_wrist",  "right_shoulder",
    "right_elbow",   "right_wrist",    "left_hip",    "left_knee",
    "left_ankle",    "right_hip",      "right_knee",  "right_ankle"};

using J = CanonicalJoint;
constexpr std::array<J, kCanonicalJointCount> kParents = {
    J::kRoot,          J::kRoot,         J::kChest,         J::kNeck,
    J::kChest,         J::kLeftShoulder, J::kLeftElbow,     J::kChest,
    J::kRightShoulder, J::kRightElbow,   J::kRoot,          J::kLeftHip,
    J::kLeftKnee,      J::kRoot,         J::kRightHip,      J::kRightKnee};

constexpr std::array<J, kCanonicalJointCount> kMirror = {
    J::kRoot,          J::kChest,         J::kNeck,          J::kHead,
    J::kRightShoulder, J::kRightElbow,    J::kRightWrist,    J::kLeftShoulder,
    J::kLeftElbow,     J::kLeftWrist,     J::kRightHip,      J::kRightKnee,
    J::kRightAnkle,    J::kLeftHip,       J::kLeftKnee,      J::kLeftAnkle};

constexpr std::uintmax_t kMaxMappingFileBytes = 1 << 20;

Status invalid(std::string_view source_name, const std::string& what) {
  return Status::InvalidArgument(std::string(source_name) + ": " + what);
}

// Top-level keys in file order, so that a key given twice is an error rather
// than nlohmann's silent "last one wins".
Result<std::vector<std::string>> top_level_keys(std::string_view text, std::string_view source_name,
                                                nlohmann::json* out) {
  std::vector<std::string> keys;
  auto callback = [&keys](int depth, nlohmann::json::parse_event_t event, nlohmann::json& parsed) {
    if (depth == 1 && event == nlohmann::json::parse_event_t::key) keys.push_back(parsed.get<std::string>());
    return true;
  };
  try {
    *out = nlohmann::json::parse(text.begin(), text.end(), callback);
  } catch (const nlohmann::json::exception& e) {
    return invalid(source_name, std::string("not valid JSON: ") + e.what());
  }
  return keys;
}

}  // namespace

std::string_view canonical_name(CanonicalJoint joint) {
  const int i = index_of(joint);
  return i >= 0 && i < kCanonicalJointCount ? kNames[i] : std::string_view("invalid");
}

std::optional<CanonicalJoint> canonical_from_name(std::string_view name) {
  for (int i = 0; i < kCanonicalJointCount; ++i) {
    if (kNames[i] == name) return joint_at(i);
  }
  return std::nullopt;
}

CanonicalJoint canonical_parent(CanonicalJoint joint) { return kParents[index_of(joint)]; }
CanonicalJoint mirror_joint(CanonicalJoint joint) { return kMirror[index_of(joint)]; }

Result<UserMapping> parse_mapping_json(std::string_view text, std::string_view source_name) {
  nlohmann::json doc;
  auto keys = top_level_keys(text, source_name, &doc);
  if (!keys.ok()) return keys.status();
  if (!doc.is_object()) return invalid(source_name, "a mapping must be a JSON object {\"root\": \"Hips\", ...}");
  std::set<std::string> seen;
  for (const auto& key : *keys) {
    if (!canonical_from_name(key)) return invalid(source_name, "unknown canonical joint \"" + key + "\"");
    if (!seen.insert(key).second) return invalid(source_name, "key \"" + key + "\" given twice");
  }
  UserMapping mapping;
  std::string missing;
  std::set<std::string> used;
  for (int i = 0; i < kCanonicalJointCount; ++i) {
    const std::string key(kNames[i]);
    auto it = doc.find(key);
    if (it == doc.end()) {
      missing += (missing.empty() ? "" : ", ") + key;
      continue;
    }
    if (!it->is_string() || it->get_ref<const std::string&>().empty()) {
      return invalid(source_name, "key \"" + key + "\": value must be a non-empty joint name string");
    }
    mapping.source_names[i] = it->get<std::string>();
    if (!used.insert(mapping.source_names[i]).second) {
      return invalid(source_name, "key \"" + key + "\": joint \"" + mapping.source_names[i] +
                                      "\" is already used for another canonical joint");
    }
  }
  if (!missing.empty()) return invalid(source_name, "missing canonical joint(s): " + missing);
  return mapping;
}

Result<UserMapping> load_mapping_file(const std::filesystem::path& path) {
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) {
    if (ec == std::errc::no_such_file_or_directory) return Status::NotFound(path.string() + ": no such mapping file");
    return Status::IOError(path.string() + ": " + ec.message());
  }
  if (size > kMaxMappingFileBytes) return invalid(path.string(), "mapping file larger than 1 MiB");
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::IOError(path.string() + ": cannot open mapping file");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) return Status::IOError(path.string() + ": read failed");
  return parse_mapping_json(text.str(), path.string());
}

}  // namespace mocapdb::skeleton
