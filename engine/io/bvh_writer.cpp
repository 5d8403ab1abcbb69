#include "engine/io/bvh_writer.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <string_view>
#include <vector>

#include "engine/io/rotation.h"
#include "engine/io/text_cursor.h"

namespace mocapdb::io {
namespace {

std::string_view channel_name(Channel c) {
  static constexpr std::string_view kNames[] = {"Xposition", "Yposition", "Zposition",
                                                "Xrotation", "Yrotation", "Zrotation"};
  return kNames[static_cast<int>(c)];
}

bool is_rotation(Channel c) { return c >= Channel::kXrotation; }

void append_number(std::string* out, double v) {
  char buf[32];
  auto [end, ec] = std::to_chars(buf, buf + sizeof buf, v);
  out->append(buf, end);
}

Status check_names(const Motion& m) {
  for (std::size_t j = 0; j < m.joints.size(); ++j) {
    // What parse_bvh reads back: words separated by single spaces, none a
    // brace, none after the first a structural keyword.
    const std::string& name = m.joints[j].name;
    bool bad = name.empty() || name.front() == ' ' || name.back() == ' ' || name.find("  ") != std::string::npos;
    for (char c : name) bad = bad || (is_space(c) && c != ' ');
    for (std::size_t at = 0; !bad && at <= name.size();) {
      const std::size_t end = std::min(name.find(' ', at), name.size());
      const std::string_view word(name.data() + at, end - at);
      // parse_bvh takes any first word but a brace; a later one ends the name
      // when it is a structural keyword.
      bad = word == "{" || word == "}" ||
            (at > 0 && (word == "OFFSET" || word == "CHANNELS" || word == "JOINT" || word == "ROOT" || word == "MOTION"));
      at = end + 1;
    }
    if (bad) return Status::InvalidArgument("write_bvh: joint " + std::to_string(j) + " has a name BVH cannot hold");
  }
  return Status::OK();
}

Status check_motion(const Motion& m) {
  if (m.joints.empty()) return Status::InvalidArgument("write_bvh: motion has no joints");
  for (std::size_t j = 0; j < m.joints.size(); ++j) {
    std::int32_t p = m.joints[j].parent;
    if (j > 0 && p == -1) return Status::NotSupported("write_bvh: more than one root joint");
    if ((j == 0) != (p == -1) || (j > 0 && (p < 0 || static_cast<std::size_t>(p) >= j))) {
      return Status::InvalidArgument("write_bvh: joint " + std::to_string(j) + " is not after its parent");
    }
  }
  MOCAPDB_RETURN_IF_ERROR(check_names(m));
  std::vector<bool> covered(m.channel_count, false);
  for (const JointDef& joint : m.joints) {
    if (joint.channel_begin > m.channel_count || joint.channels.size() > m.channel_count - joint.channel_begin) {
      return Status::InvalidArgument("write_bvh: channels of joint '" + joint.name + "' lie outside the row");
    }
    for (std::size_t i = 0; i < joint.channels.size(); ++i) {
      if (covered[joint.channel_begin + i]) return Status::InvalidArgument("write_bvh: overlapping channel columns");
      covered[joint.channel_begin + i] = true;
    }
  }
  for (bool c : covered) {
    if (!c) return Status::InvalidArgument("write_bvh: a channel column belongs to no joint");
  }
  if (m.channel_count == 0 || m.frame_count == 0) return Status::InvalidArgument("write_bvh: no channels or no frames");
  if (m.values.size() / m.channel_count != m.frame_count || m.values.size() % m.channel_count != 0) {
    return Status::InvalidArgument("write_bvh: values size is not frame_count x channel_count");
  }
  if (!(m.frame_time > 0) || !std::isfinite(m.frame_time)) return Status::InvalidArgument("write_bvh: frame_time must be > 0");
  for (double v : m.values) {
    if (!std::isfinite(v)) return Status::InvalidArgument("write_bvh: non-finite channel value");
  }
  return Status::OK();
}

// How one joint's output columns come from its input columns.
struct JointPlan {
  std::uint32_t joint = 0;
  bool baked = false;
  std::vector<Channel> out_channels;
};

class BvhWriter {
 public:
  explicit BvhWriter(const Motion& m) : m_(m), children_(m.joints.size()) {
    for (std::size_t j = 1; j < m.joints.size(); ++j) {
      children_[static_cast<std::size_t>(m.joints[j].parent)].push_back(static_cast<std::uint32_t>(j));
    }
  }
  std::string run();

 private:
  void write_hierarchy();
  void open_joint(std::uint32_t j, int depth);
  void close_joint(std::uint32_t j, int depth);
  void write_frame(const double* row);
  static std::array<double, 3> baked_rotation(const JointDef& joint, const double* in);
  // Capped so that a deeply nested skeleton does not give quadratic output.
  void indent(int depth) { out_.append(static_cast<std::size_t>(std::min(depth, 32)), '\t'); }
  void write_vector(const std::array<double, 3>& v);

  const Motion& m_;
  std::vector<std::vector<std::uint32_t>> children_;
  std::vector<JointPlan> plans_;  // depth-first order = output column order
  std::string out_;
  std::size_t row_capacity_ = 0;
};

std::string BvhWriter::run() {
  out_ = "HIERARCHY\n";
  write_hierarchy();
  out_ += "MOTION\nFrames: ";
  out_ += std::to_string(m_.frame_count);
  out_ += "\nFrame Time: ";
  append_number(&out_, m_.frame_time);
  out_ += '\n';
  std::size_t columns = 0;
  for (const JointPlan& plan : plans_) columns += plan.out_channels.size();
  row_capacity_ = columns * 25 + 1;
  out_.reserve(out_.size() + m_.values.size() * 12);
  for (std::uint64_t f = 0; f < m_.frame_count; ++f) write_frame(m_.frame(f));
  return std::move(out_);
}

void BvhWriter::write_vector(const std::array<double, 3>& v) {
  for (double x : v) {
    out_ += ' ';
    append_number(&out_, x);
  }
  out_ += '\n';
}

// Depth-first without recursion (a Motion may nest deeply): each joint is
// visited twice, once to open it and once, after its children, to close it.
void BvhWriter::write_hierarchy() {
  struct Step {
    std::uint32_t joint;
    int depth;
    bool close;
  };
  std::vector<Step> stack = {{0, 0, false}};
  while (!stack.empty()) {
    Step step = stack.back();
    stack.pop_back();
    if (step.close) {
      close_joint(step.joint, step.depth);
      continue;
    }
    open_joint(step.joint, step.depth);
    stack.push_back({step.joint, step.depth, true});
    const auto& kids = children_[step.joint];
    for (auto it = kids.rbegin(); it != kids.rend(); ++it) stack.push_back({*it, step.depth + 1, false});
  }
}

void BvhWriter::open_joint(std::uint32_t j, int depth) {
  const JointDef& joint = m_.joints[j];
  JointPlan plan;
  plan.joint = j;
  plan.baked = !is_identity(joint.pre_rotation);
  bool any_rotation = false;
  for (Channel c : joint.channels) {
    any_rotation = any_rotation || is_rotation(c);
    if (!plan.baked || !is_rotation(c)) plan.out_channels.push_back(c);
  }
  if (plan.baked && any_rotation) {
    for (Channel c : {Channel::kZrotation, Channel::kYrotation, Channel::kXrotation}) plan.out_channels.push_back(c);
  }
  indent(depth);
  out_ += depth == 0 ? "ROOT " : "JOINT ";
  out_ += joint.name;
  out_ += '\n';
  indent(depth);
  out_ += "{\n";
  indent(depth + 1);
  out_ += "OFFSET";
  write_vector(joint.offset);
  indent(depth + 1);
  out_ += "CHANNELS ";
  out_ += std::to_string(plan.out_channels.size());
  for (Channel c : plan.out_channels) {
    out_ += ' ';
    out_ += channel_name(c);
  }
  out_ += '\n';
  plans_.push_back(std::move(plan));
}

void BvhWriter::close_joint(std::uint32_t j, int depth) {
  const JointDef& joint = m_.joints[j];
  if (joint.has_end_site) {
    indent(depth + 1);
    out_ += "End Site\n";
    indent(depth + 1);
    out_ += "{\n";
    indent(depth + 2);
    out_ += "OFFSET";
    write_vector(joint.end_site);
    indent(depth + 1);
    out_ += "}\n";
  }
  indent(depth);
  out_ += "}\n";
}

// Formats straight into the output buffer: a row needs at most 25 bytes per
// value (24 for the longest shortest-form double, 1 separator) plus '\n'.
void BvhWriter::write_frame(const double* row) {
  const std::size_t old_size = out_.size();
  out_.resize(old_size + row_capacity_);
  char* p = out_.data() + old_size;
  char* const limit = out_.data() + out_.size();
  auto put = [&](double v) {
    p = std::to_chars(p, limit, v).ptr;
    *p++ = ' ';
  };
  for (const JointPlan& plan : plans_) {
    const JointDef& joint = m_.joints[plan.joint];
    const double* in = row + joint.channel_begin;
    for (std::size_t i = 0; i < joint.channels.size(); ++i) {
      if (!plan.baked || !is_rotation(joint.channels[i])) put(in[i]);
    }
    if (plan.baked && !plan.out_channels.empty() && is_rotation(plan.out_channels.back())) {
      for (double angle : baked_rotation(joint, in)) put(angle);
    }
  }
  if (p == out_.data() + old_size) *p++ = ' ';  // unreachable: check_motion wants a channel
  p[-1] = '\n';  // replaces the last separator
  out_.resize(static_cast<std::size_t>(p - out_.data()));
}

std::array<double, 3> BvhWriter::baked_rotation(const JointDef& joint, const double* in) {
  Mat3 r = joint.pre_rotation;
  for (std::size_t i = 0; i < joint.channels.size(); ++i) {
    if (is_rotation(joint.channels[i])) r = multiply(r, elementary_rotation(joint.channels[i], in[i]));
  }
  return euler_zyx_degrees(multiply(r, transpose(joint.pre_rotation)));
}

}  // namespace

Result<std::string> write_bvh(const Motion& motion) {
  MOCAPDB_RETURN_IF_ERROR(check_motion(motion));
  return BvhWriter(motion).run();
}

}  // namespace mocapdb::io
