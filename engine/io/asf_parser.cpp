// ASF (Acclaim skeleton) parsing; conventions in asf_skeleton.h.
#include <algorithm>
#include <cmath>
#include <string>
#include <unordered_map>

#include "engine/io/asf_skeleton.h"
#include "engine/io/rotation.h"
#include "engine/io/text_cursor.h"

namespace mocapdb::io {
namespace {

constexpr double kMetresPerInch = 0.0254;
constexpr double kRadToDeg = 57.295779513082320876798154814105;
constexpr std::int32_t kNoParent = -2;  // bone not (yet) named in :hierarchy
constexpr std::int32_t kRootParent = -1;

struct AsfBone {
  std::string name;
  std::array<double, 3> direction{0, 0, 0};
  double length = 0;
  Mat3 axis = kIdentity3;
  std::vector<Channel> dofs;  // file order; positions stand for tx/ty/tz
  std::uint64_t line = 0;     // of its 'begin'
  bool has_direction = false;
  bool has_length = false;
  std::int32_t parent = kNoParent;
  std::vector<std::uint32_t> children;
};

std::string lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(c >= 'A' && c <= 'Z' ? c + 32 : c);
  return out;
}

enum class Section { kNone, kSkip, kUnits, kRoot, kBonedata, kHierarchy };

class AsfParser {
 public:
  AsfParser(std::string_view text, std::string_view source, const ReaderLimits& limits)
      : cur_(text, source), limits_(limits) {}
  Result<AsfSkeleton> run();

 private:
  Status dispatch(std::string_view tok);
  Status start_section(std::string_view tok);
  Status parse_units_line(std::string_view key);
  Status parse_root_line(std::string_view key);
  Status parse_bone_line(std::string_view key);
  Status finish_bone();
  Status parse_hierarchy_line(std::string_view first);
  Status parse_numbers(std::string_view what, double* out, int count);
  Status parse_dofs(bool root, std::vector<Channel>* out);
  Status parse_axis_order(std::string_view tok, const std::array<double, 3>& angles, Mat3* out);
  Status expect_line_end(std::string_view what);
  Status build(AsfSkeleton* out);
  void add_joint(AsfSkeleton* out, std::string name, std::int32_t parent, const std::vector<Channel>& dofs);
  double to_degrees(double a) const { return degrees_ ? a : a * kRadToDeg; }

  TextCursor cur_;
  const ReaderLimits& limits_;
  Section section_ = Section::kNone;
  double length_scale_ = 1.0;
  bool degrees_ = true;
  bool seen_root_ = false;
  bool seen_hierarchy_ = false;
  std::array<double, 3> root_position_{0, 0, 0};
  std::vector<Channel> root_order_;
  std::vector<AsfBone> bones_;
  bool in_bone_ = false;
  std::vector<std::uint32_t> root_children_;
  std::unordered_map<std::string, std::uint32_t> bone_index_;
};

Result<AsfSkeleton> AsfParser::run() {
  bool any = false;
  for (;;) {
    std::string_view tok = cur_.next_token('#');
    if (tok.empty()) break;
    any = true;
    MOCAPDB_RETURN_IF_ERROR(dispatch(tok));
  }
  if (!any) return cur_.error("empty ASF file");
  if (in_bone_) return cur_.error("unexpected end of file inside a bone (missing 'end')");
  if (!seen_root_) return cur_.error("missing :root section");
  if (!seen_hierarchy_) return cur_.error("missing :hierarchy section");
  AsfSkeleton out;
  MOCAPDB_RETURN_IF_ERROR(build(&out));
  return out;
}

Status AsfParser::dispatch(std::string_view tok) {
  if (tok[0] == ':') return start_section(tok);
  switch (section_) {
    case Section::kNone:
      return cur_.error("expected an ASF keyword such as :version or :root, got " + quote_token(tok));
    case Section::kSkip: cur_.skip_line(); return Status::OK();
    case Section::kUnits: return parse_units_line(tok);
    case Section::kRoot: return parse_root_line(tok);
    case Section::kBonedata: return parse_bone_line(tok);
    case Section::kHierarchy: return parse_hierarchy_line(tok);
  }
  return Status::OK();
}

Status AsfParser::start_section(std::string_view tok) {
  if (in_bone_) return cur_.error("section " + quote_token(tok) + " inside a bone (missing 'end')");
  std::string key = lower(tok);
  if (key == ":units") {
    section_ = Section::kUnits;
  } else if (key == ":root") {
    section_ = Section::kRoot;
    seen_root_ = true;
  } else if (key == ":bonedata") {
    section_ = Section::kBonedata;
  } else if (key == ":hierarchy") {
    section_ = Section::kHierarchy;
    seen_hierarchy_ = true;
  } else {
    section_ = Section::kSkip;  // :version, :name, :documentation, :skin, ...
  }
  cur_.skip_line();
  return Status::OK();
}

Status AsfParser::expect_line_end(std::string_view what) {
  cur_.skip_blanks();
  if (!cur_.at_line_end() && *cur_.pos() != '#') {
    return cur_.error("unexpected " + quote_token(cur_.line_token()) + " after " + std::string(what));
  }
  cur_.skip_line();
  return Status::OK();
}

Status AsfParser::parse_numbers(std::string_view what, double* out, int count) {
  for (int i = 0; i < count; ++i) {
    std::string_view tok = cur_.line_token();
    if (tok.empty()) return cur_.error(std::string(what) + " needs " + std::to_string(count) + " numbers");
    NumberError e = parse_double(tok, &out[i]);
    if (e == NumberError::kNotFinite) return cur_.error("non-finite number " + quote_token(tok) + " in " + std::string(what));
    if (e != NumberError::kOk) return cur_.error("not a number: " + quote_token(tok) + " in " + std::string(what));
    if (std::fabs(out[i]) > limits_.max_abs_value)
      return cur_.error(std::string(what) + " value " + quote_token(tok) + " is beyond +-" +
                        bound_text(limits_.max_abs_value));
  }
  return Status::OK();
}

Status AsfParser::parse_units_line(std::string_view key) {
  std::string k = lower(key);
  if (k == "length") {
    MOCAPDB_RETURN_IF_ERROR(parse_numbers("length", &length_scale_, 1));
    if (!(length_scale_ >= limits_.min_length_unit))
      return cur_.error("units length must be at least " + bound_text(limits_.min_length_unit));
  } else if (k == "angle") {
    std::string unit = lower(cur_.line_token());
    if (unit != "deg" && unit != "rad") return cur_.error("units angle must be 'deg' or 'rad'");
    degrees_ = unit == "deg";
  } else {
    cur_.skip_line();  // mass and other units do not affect the Motion
    return Status::OK();
  }
  return expect_line_end(key);
}

Status AsfParser::parse_root_line(std::string_view key) {
  std::string k = lower(key);
  if (k == "order") {
    MOCAPDB_RETURN_IF_ERROR(parse_dofs(true, &root_order_));
  } else if (k == "position") {
    MOCAPDB_RETURN_IF_ERROR(parse_numbers("root position", root_position_.data(), 3));
  } else if (k == "orientation") {
    std::array<double, 3> ignored;  // see asf_skeleton.h: cancels out
    MOCAPDB_RETURN_IF_ERROR(parse_numbers("root orientation", ignored.data(), 3));
  } else if (k == "axis") {
    Mat3 ignored;
    MOCAPDB_RETURN_IF_ERROR(parse_axis_order(cur_.line_token(), {0, 0, 0}, &ignored));
  } else {
    return cur_.error("unknown :root field " + quote_token(key));
  }
  return expect_line_end(key);
}

Status AsfParser::parse_dofs(bool root, std::vector<Channel>* out) {
  static constexpr std::pair<std::string_view, Channel> kDofs[] = {
      {"tx", Channel::kXposition}, {"ty", Channel::kYposition}, {"tz", Channel::kZposition},
      {"rx", Channel::kXrotation}, {"ry", Channel::kYrotation}, {"rz", Channel::kZrotation}};
  out->clear();
  for (std::string_view tok = cur_.line_token(); !tok.empty() && tok[0] != '#'; tok = cur_.line_token()) {
    std::string name = lower(tok);
    if (name == "l") return cur_.error("length dof 'l' is not supported (Motion has no bone-length channel)");
    auto it = std::find_if(std::begin(kDofs), std::end(kDofs), [&](const auto& d) { return d.first == name; });
    if (it == std::end(kDofs)) return cur_.error("unknown dof " + quote_token(tok));
    if (!root && name[0] == 't') {
      return cur_.error("translation dof " + quote_token(tok) + " on a bone is not supported (only the root may translate)");
    }
    if (std::find(out->begin(), out->end(), it->second) != out->end()) {
      return cur_.error("dof " + quote_token(tok) + " listed twice");
    }
    out->push_back(it->second);
  }
  return Status::OK();
}

// `angles` are in the ASF angle unit; `tok` names the axes in application
// order, so "XYZ" yields Rz * Ry * Rx.
Status AsfParser::parse_axis_order(std::string_view tok, const std::array<double, 3>& angles, Mat3* out) {
  std::string order = lower(tok);
  bool valid = order.size() == 3 && std::is_permutation(order.begin(), order.end(), std::string("xyz").begin());
  if (!valid) return cur_.error("axis order must be a permutation of XYZ, got " + quote_token(tok));
  Mat3 m = kIdentity3;
  for (char axis : order) {
    int i = axis - 'x';
    Channel c = static_cast<Channel>(static_cast<int>(Channel::kXrotation) + i);
    m = multiply(elementary_rotation(c, to_degrees(angles[static_cast<std::size_t>(i)])), m);
  }
  *out = m;
  return Status::OK();
}

Status AsfParser::parse_bone_line(std::string_view key) {
  std::string k = lower(key);
  if (k == "begin") {
    if (in_bone_) return cur_.error("'begin' inside a bone (missing 'end')");
    if (bones_.size() + 1 >= limits_.max_joints) {
      return cur_.error("more bones than the limit of " + std::to_string(limits_.max_joints));
    }
    in_bone_ = true;
    bones_.emplace_back();
    bones_.back().line = cur_.line();
    return expect_line_end(key);
  }
  if (!in_bone_) return cur_.error("expected 'begin' in :bonedata, got " + quote_token(key));
  AsfBone& bone = bones_.back();
  if (k == "end") return finish_bone();
  if (k == "name") {
    std::string_view name = cur_.line_token();
    if (name.empty()) return cur_.error("bone name missing");
    bone.name = std::string(name);
  } else if (k == "direction") {
    MOCAPDB_RETURN_IF_ERROR(parse_numbers("direction", bone.direction.data(), 3));
    bone.has_direction = true;
  } else if (k == "length") {
    MOCAPDB_RETURN_IF_ERROR(parse_numbers("length", &bone.length, 1));
    if (bone.length < 0) return cur_.error("negative bone length");
    bone.has_length = true;
  } else if (k == "axis") {
    std::array<double, 3> angles;
    MOCAPDB_RETURN_IF_ERROR(parse_numbers("axis", angles.data(), 3));
    MOCAPDB_RETURN_IF_ERROR(parse_axis_order(cur_.line_token(), angles, &bone.axis));
  } else if (k == "dof") {
    MOCAPDB_RETURN_IF_ERROR(parse_dofs(false, &bone.dofs));
  } else if (k == "id" || k == "limits" || k == "bodymass" || k == "cofmass" || key[0] == '(') {
    cur_.skip_line();  // not needed for the Motion; limits continue on '(' lines
    return Status::OK();
  } else {
    return cur_.error("unknown bone field " + quote_token(key));
  }
  return expect_line_end(key);
}

Status AsfParser::finish_bone() {
  AsfBone& bone = bones_.back();
  auto where = [&](std::string problem) { return cur_.error_at(bone.line, std::move(problem)); };
  if (bone.name.empty()) return where("bone without a name");
  if (!bone.has_direction) return where("bone " + quote_token(bone.name) + " has no direction");
  if (!bone.has_length) return where("bone " + quote_token(bone.name) + " has no length");
  if (lower(bone.name) == "root") return where("a bone may not be called 'root'");
  auto [it, inserted] = bone_index_.emplace(bone.name, static_cast<std::uint32_t>(bones_.size() - 1));
  if (!inserted) return where("bone " + quote_token(bone.name) + " defined twice");
  in_bone_ = false;
  return expect_line_end("end");
}

Status AsfParser::parse_hierarchy_line(std::string_view first) {
  std::string k = lower(first);
  if (k == "begin" || k == "end") return expect_line_end(first);
  std::int32_t parent = kRootParent;
  if (k != "root") {
    auto it = bone_index_.find(std::string(first));
    if (it == bone_index_.end()) return cur_.error(":hierarchy names unknown bone " + quote_token(first));
    parent = static_cast<std::int32_t>(it->second);
  }
  for (std::string_view tok = cur_.line_token(); !tok.empty() && tok[0] != '#'; tok = cur_.line_token()) {
    auto it = bone_index_.find(std::string(tok));
    if (it == bone_index_.end()) return cur_.error(":hierarchy names unknown bone " + quote_token(tok));
    AsfBone& child = bones_[it->second];
    if (child.parent != kNoParent) return cur_.error("bone " + quote_token(tok) + " is given two parents");
    if (static_cast<std::int32_t>(it->second) == parent) return cur_.error("bone " + quote_token(tok) + " is its own parent");
    child.parent = parent;
    (parent == kRootParent ? root_children_ : bones_[static_cast<std::size_t>(parent)].children).push_back(it->second);
  }
  cur_.skip_line();
  return Status::OK();
}

void AsfParser::add_joint(AsfSkeleton* out, std::string name, std::int32_t parent, const std::vector<Channel>& dofs) {
  Motion& m = out->motion;
  JointDef joint;
  joint.name = std::move(name);
  joint.parent = parent;
  joint.channel_begin = m.channel_count;
  for (Channel c : dofs) {
    if (c <= Channel::kZposition) joint.channels.push_back(c);
  }
  for (Channel c : {Channel::kZrotation, Channel::kYrotation, Channel::kXrotation}) {
    if (std::find(dofs.begin(), dofs.end(), c) != dofs.end()) joint.channels.push_back(c);
  }
  out->first_target.push_back(static_cast<std::uint32_t>(out->targets.size()));
  out->dof_count.push_back(static_cast<std::uint32_t>(dofs.size()));
  for (Channel c : dofs) {
    auto pos = std::find(joint.channels.begin(), joint.channels.end(), c) - joint.channels.begin();
    out->targets.push_back({joint.channel_begin + static_cast<std::uint32_t>(pos), c >= Channel::kXrotation});
  }
  m.channel_count += static_cast<std::uint32_t>(joint.channels.size());
  m.joints.push_back(std::move(joint));
}

Status AsfParser::build(AsfSkeleton* out) {
  for (const AsfBone& bone : bones_) {
    if (bone.parent == kNoParent) {
      return cur_.error_at(bone.line, "bone " + quote_token(bone.name) + " is not attached in :hierarchy");
    }
  }
  Motion& m = out->motion;
  m.format = SourceFormat::kAsfAmc;
  m.metres_per_unit = kMetresPerInch / length_scale_;
  out->angles_in_degrees = degrees_;
  add_joint(out, "root", -1, root_order_);
  m.joints[0].offset = root_position_;
  struct Visit { std::uint32_t bone; std::int32_t parent_joint; std::uint32_t depth; };
  std::vector<Visit> stack;
  for (auto it = root_children_.rbegin(); it != root_children_.rend(); ++it) stack.push_back({*it, 0, 2});
  while (!stack.empty()) {
    Visit v = stack.back();
    stack.pop_back();
    const AsfBone& bone = bones_[v.bone];
    if (v.depth > limits_.max_depth) {
      return cur_.error_at(bone.line, "hierarchy deeper than the limit of " + std::to_string(limits_.max_depth));
    }
    add_joint(out, bone.name, v.parent_joint, bone.dofs);
    JointDef& joint = m.joints.back();
    joint.pre_rotation = bone.axis;
    if (bone.parent != kRootParent) {
      const AsfBone& parent = bones_[static_cast<std::size_t>(bone.parent)];
      for (int i = 0; i < 3; ++i) joint.offset[i] = parent.direction[i] * parent.length;
    }
    if (bone.children.empty()) {
      joint.has_end_site = true;
      for (int i = 0; i < 3; ++i) joint.end_site[i] = bone.direction[i] * bone.length;
    }
    auto self = static_cast<std::int32_t>(m.joints.size() - 1);
    for (auto it = bone.children.rbegin(); it != bone.children.rend(); ++it) stack.push_back({*it, self, v.depth + 1});
  }
  if (m.joints.size() != bones_.size() + 1) {
    return cur_.error(":hierarchy has a cycle of bones not connected to the root");
  }
  return Status::OK();
}

}  // namespace

Result<AsfSkeleton> parse_asf(std::string_view text, std::string_view source, const ReaderLimits& limits) {
  text = without_utf8_bom(text);
  if (auto lf = lone_cr_as_newline(text)) return AsfParser(*lf, source, limits).run();
  return AsfParser(text, source, limits).run();
}

}  // namespace mocapdb::io
