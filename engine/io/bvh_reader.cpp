#include "engine/io/bvh_reader.h"

#include <cstdio>

#include <algorithm>
#include <cmath>
#include <charconv>
#include <vector>

#include "engine/io/file_text.h"
#include "engine/io/text_cursor.h"

namespace mocapdb::io {
namespace {

constexpr std::uint32_t kMaxChannelsPerJoint = 6;

bool iequals(std::string_view a, std::string_view b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
           return (x | 0x20) == (y | 0x20);
         });
}

bool channel_from_name(std::string_view name, Channel* out) {
  static constexpr std::pair<std::string_view, Channel> kNames[] = {
      {"Xposition", Channel::kXposition}, {"Yposition", Channel::kYposition},
      {"Zposition", Channel::kZposition}, {"Xrotation", Channel::kXrotation},
      {"Yrotation", Channel::kYrotation}, {"Zrotation", Channel::kZrotation}};
  for (const auto& [text, channel] : kNames) {
    if (iequals(name, text)) {
      *out = channel;
      return true;
    }
  }
  return false;
}

std::string_view token_at(const char* p, const char* end) {
  const char* q = p;
  while (q != end && !is_space(*q)) ++q;
  return {p, static_cast<std::size_t>(q - p)};
}

class BvhParser {
 public:
  BvhParser(std::string_view text, std::string_view source, const ReaderLimits& limits)
      : cur_(text, source), limits_(limits) {}

  Result<Motion> run();

 private:
  struct OpenJoint {
    std::size_t index;
    bool have_offset;
    bool have_channels;
  };
  Status parse_hierarchy();
  Status parse_joints();
  Status open_joint(std::int32_t parent, std::vector<OpenJoint>* open);
  Status parse_vector(std::string_view what, std::array<double, 3>* out);
  Status parse_channels(std::size_t index);
  Status parse_end_site(std::size_t index);
  Status parse_motion_header();
  Status parse_frame_count();
  Status parse_frames();
  Status parse_row(std::uint64_t row);
  Status expect(std::string_view keyword, std::string_view context);

  TextCursor cur_;
  const ReaderLimits& limits_;
  Motion motion_;
};

Result<Motion> BvhParser::run() {
  motion_.format = SourceFormat::kBvh;
  MOCAPDB_RETURN_IF_ERROR(parse_hierarchy());
  MOCAPDB_RETURN_IF_ERROR(parse_motion_header());
  MOCAPDB_RETURN_IF_ERROR(parse_frames());
  return std::move(motion_);
}

Status BvhParser::expect(std::string_view keyword, std::string_view context) {
  std::string_view tok = cur_.next_token();
  if (tok == keyword) return Status::OK();
  if (tok.empty()) {
    return cur_.error("unexpected end of file: expected '" + std::string(keyword) + "' " + std::string(context));
  }
  return cur_.error("expected '" + std::string(keyword) + "' " + std::string(context) + ", got " + quote_token(tok));
}

Status BvhParser::parse_hierarchy() {
  std::string_view first = cur_.next_token();  // a byte-order mark is gone (parse_bvh)
  if (first.empty() && cur_.at_end()) return cur_.error("empty file (expected HIERARCHY)");
  if (first != "HIERARCHY") return cur_.error("expected HIERARCHY at the start of a BVH file, got " + quote_token(first));
  MOCAPDB_RETURN_IF_ERROR(expect("ROOT", "after HIERARCHY"));
  MOCAPDB_RETURN_IF_ERROR(parse_joints());
  std::string_view tok = cur_.next_token();
  if (tok == "MOTION") return Status::OK();
  if (tok.empty()) return cur_.error("missing MOTION section (the file ends after the hierarchy)");
  if (tok == "ROOT") return cur_.error("a second ROOT: files with several skeletons are not supported");
  return cur_.error("expected MOTION after the hierarchy, got " + quote_token(tok));
}

// Appends the joint named by the words after JOINT / ROOT on its line (3ds
// Max Biped writes "JOINT Bip01 L Thigh": joined by single spaces; a rig may
// say "Tail End") up to a '{', reads its '{' and pushes it on `open` (the
// joints whose '}' is still to come). A word that is a structural keyword
// of the format (or '}') ends the name with the error of a missing '{'.
Status BvhParser::open_joint(std::int32_t parent, std::vector<OpenJoint>* open) {
  std::string_view first = cur_.next_token();
  if (first.empty()) return cur_.error("unexpected end of file: expected a joint name");
  if (first == "{" || first == "}") return cur_.error("joint without a name");
  const std::uint64_t name_line = cur_.line();
  std::string name(first);
  bool brace_read = false;
  for (std::string_view word = cur_.line_token(); !word.empty(); word = cur_.line_token()) {
    if (word == "{") {
      brace_read = true;
      break;
    }
    // A structural keyword (not "End": "Tail End" is a name) means a
    // missing '{': reported as before names could hold spaces.
    if (word == "}" || word == "OFFSET" || word == "CHANNELS" || word == "JOINT" || word == "ROOT" ||
        word == "MOTION")
      return cur_.error_at(name_line, "expected '{' after the joint name " + quote_token(name) + ", got " +
                                          quote_token(word));
    name += ' ';
    name += word;
  }
  if (open->size() + 1 > limits_.max_depth) {
    return cur_.error("hierarchy deeper than the limit of " + std::to_string(limits_.max_depth));
  }
  if (motion_.joints.size() >= limits_.max_joints) {
    return cur_.error("more joints than the limit of " + std::to_string(limits_.max_joints));
  }
  JointDef joint;
  joint.name = name;
  joint.parent = parent;
  joint.channel_begin = motion_.channel_count;
  motion_.joints.push_back(std::move(joint));
  if (!brace_read) MOCAPDB_RETURN_IF_ERROR(expect("{", "after the joint name " + quote_token(name)));
  open->push_back({motion_.joints.size() - 1, false, false});
  return Status::OK();
}

// The whole ROOT ... } block, iteratively (a hostile file may nest deeply).
Status BvhParser::parse_joints() {
  std::vector<OpenJoint> open;
  MOCAPDB_RETURN_IF_ERROR(open_joint(-1, &open));
  while (!open.empty()) {
    OpenJoint& top = open.back();
    const std::size_t index = top.index;
    const std::string& name = motion_.joints[index].name;
    std::string_view tok = cur_.next_token();
    if (tok == "}") {
      open.pop_back();
    } else if (tok.empty()) {
      return cur_.error("unexpected end of file inside joint " + quote_token(name) + " (missing '}')");
    } else if (tok == "OFFSET") {
      if (top.have_offset) return cur_.error("second OFFSET in joint " + quote_token(name));
      top.have_offset = true;
      MOCAPDB_RETURN_IF_ERROR(parse_vector("OFFSET", &motion_.joints[index].offset));
    } else if (tok == "CHANNELS") {
      if (top.have_channels) return cur_.error("second CHANNELS in joint " + quote_token(name));
      if (motion_.joints.size() != index + 1) return cur_.error("CHANNELS after a child joint");
      top.have_channels = true;
      MOCAPDB_RETURN_IF_ERROR(parse_channels(index));
    } else if (tok == "JOINT") {
      MOCAPDB_RETURN_IF_ERROR(open_joint(static_cast<std::int32_t>(index), &open));
    } else if (tok == "End") {
      MOCAPDB_RETURN_IF_ERROR(expect("Site", "after 'End'"));
      MOCAPDB_RETURN_IF_ERROR(parse_end_site(index));
    } else if (tok == "ROOT" || tok == "MOTION") {
      return cur_.error("unbalanced braces: " + std::string(tok) + " inside joint " + quote_token(name));
    } else {
      return cur_.error("unexpected " + quote_token(tok) + " in joint " + quote_token(name));
    }
  }
  return Status::OK();
}

Status BvhParser::parse_vector(std::string_view what, std::array<double, 3>* out) {
  for (double& v : *out) {
    std::string_view tok = cur_.next_token();
    if (tok.empty()) return cur_.error("unexpected end of file: " + std::string(what) + " needs 3 numbers");
    NumberError e = parse_double(tok, &v);
    if (e == NumberError::kNotFinite) return cur_.error("non-finite number " + quote_token(tok) + " in " + std::string(what));
    if (e != NumberError::kOk) return cur_.error("not a number: " + quote_token(tok) + " in " + std::string(what));
    if (std::fabs(v) > limits_.max_abs_value)
      return cur_.error(std::string(what) + " value " + quote_token(tok) + " is beyond +-" +
                        bound_text(limits_.max_abs_value));
  }
  return Status::OK();
}

Status BvhParser::parse_channels(std::size_t index) {
  const std::uint64_t line = cur_.line();
  std::string_view count_tok = cur_.next_token();
  std::uint32_t count = 0;
  auto [next, ec] = std::from_chars(count_tok.data(), count_tok.data() + count_tok.size(), count);
  if (count_tok.empty() || ec != std::errc() || next != count_tok.data() + count_tok.size() ||
      count > kMaxChannelsPerJoint) {
    return cur_.error("CHANNELS count must be a whole number from 0 to 6, got " + quote_token(count_tok));
  }
  JointDef& joint = motion_.joints[index];
  for (std::uint32_t i = 0; i < count; ++i) {
    std::string_view tok = cur_.next_token();
    Channel channel{};
    if (!channel_from_name(tok, &channel)) {
      if (tok.empty() || tok == "}" || tok == "JOINT" || tok == "End" || tok == "OFFSET") {
        return cur_.error_at(line, "CHANNELS " + std::to_string(count) + " lists only " + std::to_string(i) +
                                       " channel names");
      }
      return cur_.error("unknown channel name " + quote_token(tok));
    }
    if (std::find(joint.channels.begin(), joint.channels.end(), channel) != joint.channels.end()) {
      return cur_.error("channel " + quote_token(tok) + " listed twice for joint " + quote_token(joint.name));
    }
    joint.channels.push_back(channel);
  }
  joint.channel_begin = motion_.channel_count;
  motion_.channel_count += count;
  return Status::OK();
}

Status BvhParser::parse_end_site(std::size_t index) {
  JointDef& joint = motion_.joints[index];
  if (joint.has_end_site) return cur_.error("second End Site in joint " + quote_token(joint.name));
  MOCAPDB_RETURN_IF_ERROR(expect("{", "after End Site"));
  MOCAPDB_RETURN_IF_ERROR(expect("OFFSET", "in End Site"));
  MOCAPDB_RETURN_IF_ERROR(parse_vector("OFFSET", &joint.end_site));
  MOCAPDB_RETURN_IF_ERROR(expect("}", "closing End Site"));
  joint.has_end_site = true;
  return Status::OK();
}

Status BvhParser::parse_motion_header() {
  MOCAPDB_RETURN_IF_ERROR(expect("Frames:", "after MOTION"));
  MOCAPDB_RETURN_IF_ERROR(parse_frame_count());
  MOCAPDB_RETURN_IF_ERROR(expect("Frame", "(Frame Time) after Frames"));
  MOCAPDB_RETURN_IF_ERROR(expect("Time:", "after 'Frame'"));
  std::string_view tok = cur_.line_token();
  double frame_time = 0;
  if (tok.empty()) return cur_.error("Frame Time: needs a number");
  if (parse_double(tok, &frame_time) != NumberError::kOk || !(frame_time > 0)) {
    return cur_.error("Frame Time must be a positive number, got " + quote_token(tok));
  }
  if (frame_time < limits_.min_frame_time || frame_time > limits_.max_frame_time) {
    char range[96];
    std::snprintf(range, sizeof range, "Frame Time %s is outside %g..%g seconds", std::string(tok).c_str(),
                  limits_.min_frame_time, limits_.max_frame_time);
    return cur_.error(range);
  }
  if (!cur_.at_line_end()) return cur_.error("unexpected text after the Frame Time");
  motion_.frame_time = frame_time;
  if (motion_.channel_count == 0) return cur_.error("the hierarchy declares no channels");
  cur_.skip_line();
  return Status::OK();
}

Status BvhParser::parse_frame_count() {
  std::string_view tok = cur_.line_token();
  if (tok.empty()) return cur_.error("Frames: needs a number");
  if (tok[0] == '-') return cur_.error("negative frame count " + quote_token(tok));
  std::uint64_t frames = 0;
  auto [next, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), frames);
  if (ec == std::errc::result_out_of_range) return cur_.error("absurd frame count " + quote_token(tok));
  if (ec != std::errc() || next != tok.data() + tok.size()) {
    return cur_.error("frame count is not a whole number: " + quote_token(tok));
  }
  if (frames == 0) return cur_.error("Frames: 0 (a clip needs at least one frame)");
  if (frames > limits_.max_frames) {
    return cur_.error("frame count " + std::to_string(frames) + " exceeds the limit of " +
                      std::to_string(limits_.max_frames));
  }
  std::uint64_t channels = motion_.channel_count;
  if (channels != 0 && frames > limits_.max_values / channels) {
    return cur_.error(std::to_string(frames) + " frames x " + std::to_string(channels) +
                      " channels exceeds the limit of " + std::to_string(limits_.max_values) + " values");
  }
  motion_.frame_count = frames;
  return Status::OK();
}

Status BvhParser::parse_frames() {
  std::uint64_t total = motion_.frame_count * motion_.channel_count;
  // Each value needs at least one digit and one separator.
  std::uint64_t can_hold = cur_.remaining() / 2 + 1;
  motion_.values.reserve(static_cast<std::size_t>(std::min(total, can_hold)));
  for (std::uint64_t row = 0; row < motion_.frame_count; ++row) {
    for (;;) {  // skip blank lines
      cur_.skip_blanks();
      if (cur_.at_end()) {
        return cur_.error("file ends after " + std::to_string(row) + " of the " +
                          std::to_string(motion_.frame_count) + " declared frames (truncated?)");
      }
      if (*cur_.pos() != '\n') break;
      cur_.skip_line();
    }
    MOCAPDB_RETURN_IF_ERROR(parse_row(row));
  }
  cur_.skip_space();
  if (!cur_.at_end()) {
    return cur_.error("data after the " + std::to_string(motion_.frame_count) + " declared frames: " +
                      quote_token(token_at(cur_.pos(), cur_.end())));
  }
  return Status::OK();
}

// Hot loop: one frame row, straight from the text into values.
Status BvhParser::parse_row(std::uint64_t row) {
  const char* p = cur_.pos();
  const char* end = cur_.end();
  const std::uint32_t channels = motion_.channel_count;
  for (std::uint32_t c = 0; c < channels; ++c) {
    while (p != end && is_blank(*p)) ++p;
    if (p == end || *p == '\n') {
      cur_.advance_to(p, 0);
      return cur_.error("frame " + std::to_string(row + 1) + " has " + std::to_string(c) + " values, expected " +
                        std::to_string(channels));
    }
    double v;
    const char* start = p;
    NumberError e = parse_double_prefix(&p, end, &v);
    if (e != NumberError::kOk) {
      cur_.advance_to(start, 0);
      return cur_.error(std::string(e == NumberError::kNotFinite ? "non-finite value " : "not a number: ") +
                        quote_token(token_at(start, end)) + " in frame " + std::to_string(row + 1));
    }
    if (std::fabs(v) > limits_.max_abs_value) {
      cur_.advance_to(start, 0);
      return cur_.error("value " + quote_token(token_at(start, end)) + " in frame " + std::to_string(row + 1) +
                        " is beyond +-" + bound_text(limits_.max_abs_value));
    }
    motion_.values.push_back(v);
  }
  cur_.advance_to(p, 0);
  if (!cur_.at_line_end()) {
    return cur_.error("frame " + std::to_string(row + 1) + " has more than " + std::to_string(channels) + " values");
  }
  cur_.skip_line();
  return Status::OK();
}

}  // namespace

Result<Motion> parse_bvh(std::string_view text, std::string_view source_name, const ReaderLimits& limits) {
  text = without_utf8_bom(text);
  if (auto lf = lone_cr_as_newline(text)) return BvhParser(*lf, source_name, limits).run();
  return BvhParser(text, source_name, limits).run();
}

Result<Motion> read_bvh_file(const std::filesystem::path& path, const ReaderLimits& limits) {
  Result<std::string> text = read_file_text(path, limits.max_file_bytes);
  if (!text.ok()) return text.status();
  return parse_bvh(*text, path.string(), limits);
}

}  // namespace mocapdb::io
