// AMC motion parsing on top of an ASF skeleton; the public ASF/AMC entry
// points and the ASF lookup for an AMC file.
#include <algorithm>
#include <cmath>
#include <charconv>
#include <string>
#include <unordered_map>

#include "engine/io/asf_amc_reader.h"
#include "engine/io/asf_skeleton.h"
#include "engine/io/file_text.h"
#include "engine/io/text_cursor.h"

namespace mocapdb::io {
namespace {

constexpr double kRadToDeg = 57.295779513082320876798154814105;
constexpr double kDefaultFps = 120.0;

bool is_frame_number(std::string_view tok, std::uint64_t* out) {
  auto [next, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), *out);
  return ec == std::errc() && next == tok.data() + tok.size();
}

class AmcParser {
 public:
  AmcParser(AsfSkeleton* skeleton, std::string_view text, std::string_view source, std::string_view asf_name,
            const ReaderLimits& limits)
      : skel_(*skeleton), motion_(skeleton->motion), cur_(text, source), asf_name_(asf_name), limits_(limits) {}
  Status run();

 private:
  Status parse_header();
  Status start_frame(std::string_view number_token);
  Status finish_frame();
  Status parse_bone_line(std::string_view name);

  AsfSkeleton& skel_;
  Motion& motion_;
  TextCursor cur_;
  std::string_view asf_name_;
  const ReaderLimits& limits_;
  bool degrees_ = true;
  std::unordered_map<std::string_view, std::uint32_t> joint_by_name_;
  std::vector<std::uint8_t> seen_;  // per joint, in the current frame
  std::uint32_t required_ = 0;      // joints with dofs
  std::uint32_t seen_count_ = 0;
  std::uint64_t frame_number_ = 0;
  std::uint64_t frame_line_ = 0;
  double* row_ = nullptr;
};

Status AmcParser::run() {
  degrees_ = skel_.angles_in_degrees;
  motion_.frame_time = 1.0 / kDefaultFps;
  for (std::size_t j = 0; j < motion_.joints.size(); ++j) {
    joint_by_name_.emplace(motion_.joints[j].name, static_cast<std::uint32_t>(j));
    if (skel_.dof_count[j] > 0) ++required_;
  }
  seen_.assign(motion_.joints.size(), 0);
  MOCAPDB_RETURN_IF_ERROR(parse_header());
  for (;;) {
    std::string_view tok = cur_.next_token('#');
    if (tok.empty()) break;
    std::uint64_t number = 0;
    if (is_frame_number(tok, &number)) {
      MOCAPDB_RETURN_IF_ERROR(start_frame(tok));
    } else {
      MOCAPDB_RETURN_IF_ERROR(parse_bone_line(tok));
    }
  }
  if (motion_.frame_count == 0) return cur_.error("no frames in the AMC file");
  return finish_frame();
}

Status AmcParser::parse_header() {
  bool any = false;
  for (;;) {
    cur_.skip_space('#');
    if (cur_.at_end()) {
      return cur_.error(any ? "AMC file ends before its first frame" : "empty AMC file");
    }
    if (*cur_.pos() != ':') return Status::OK();
    any = true;
    std::string_view tok = cur_.line_token();
    std::string key(tok);
    for (char& c : key) c = static_cast<char>(c >= 'a' && c <= 'z' ? c - 32 : c);
    if (key == ":DEGREES") {
      degrees_ = true;
    } else if (key == ":RADIANS") {
      degrees_ = false;
    } else if (key == ":SAMPLES-PER-SECOND") {
      double fps = 0;
      std::string_view value = cur_.line_token();
      if (parse_double(value, &fps) != NumberError::kOk || !(fps > 0) || fps > 1e6) {
        return cur_.error(":SAMPLES-PER-SECOND needs a positive rate, got " + quote_token(value));
      }
      // The frame-time bounds a BVH's Frame Time has (reader_limits.h).
      if (1.0 / fps < limits_.min_frame_time || 1.0 / fps > limits_.max_frame_time)
        return cur_.error(":SAMPLES-PER-SECOND " + std::string(value) + " is outside " +
                          std::to_string(1.0 / limits_.max_frame_time) + ".." +
                          std::to_string(1.0 / limits_.min_frame_time) + " frames per second");
      motion_.frame_time = 1.0 / fps;
    }
    cur_.skip_line();  // :FULLY-SPECIFIED and other flags carry no data we need
  }
}

Status AmcParser::start_frame(std::string_view number_token) {
  std::uint64_t number = 0;
  (void)is_frame_number(number_token, &number);
  if (motion_.frame_count > 0) {
    MOCAPDB_RETURN_IF_ERROR(finish_frame());
    if (number != frame_number_ + 1) {
      return cur_.error("frame number " + std::to_string(number) + " does not follow frame " +
                        std::to_string(frame_number_));
    }
  }
  if (!cur_.at_line_end() && *cur_.pos() != '#') {
    return cur_.error("unexpected " + quote_token(cur_.line_token()) + " after the frame number");
  }
  if (motion_.frame_count + 1 > limits_.max_frames) {
    return cur_.error("more frames than the limit of " + std::to_string(limits_.max_frames));
  }
  std::uint64_t channels = motion_.channel_count;
  if (channels != 0 && motion_.frame_count + 1 > limits_.max_values / channels) {
    return cur_.error("more values than the limit of " + std::to_string(limits_.max_values));
  }
  frame_number_ = number;
  frame_line_ = cur_.line();
  ++motion_.frame_count;
  motion_.values.resize(motion_.values.size() + channels, 0.0);
  row_ = motion_.values.data() + (motion_.frame_count - 1) * channels;
  std::fill(seen_.begin(), seen_.end(), 0);
  seen_count_ = 0;
  return Status::OK();
}

Status AmcParser::finish_frame() {
  if (seen_count_ == required_) return Status::OK();
  for (std::size_t j = 0; j < seen_.size(); ++j) {
    if (skel_.dof_count[j] > 0 && !seen_[j]) {
      return cur_.error_at(frame_line_, "frame " + std::to_string(frame_number_) + " lacks bone " +
                                            quote_token(motion_.joints[j].name));
    }
  }
  return Status::OK();
}

Status AmcParser::parse_bone_line(std::string_view name) {
  if (motion_.frame_count == 0) return cur_.error("bone data before the first frame number: " + quote_token(name));
  auto it = joint_by_name_.find(name);
  if (it == joint_by_name_.end()) {
    return cur_.error("bone " + quote_token(name) + " is not in the ASF " + std::string(asf_name_));
  }
  std::uint32_t j = it->second;
  if (seen_[j]) return cur_.error("bone " + quote_token(name) + " appears twice in frame " + std::to_string(frame_number_));
  seen_[j] = 1;
  std::uint32_t count = skel_.dof_count[j];
  if (count > 0) ++seen_count_;
  const AmcValueTarget* targets = skel_.targets.data() + skel_.first_target[j];
  for (std::uint32_t i = 0; i < count; ++i) {
    std::string_view tok = cur_.line_token();
    if (tok.empty() || tok[0] == '#') {
      return cur_.error("bone " + quote_token(name) + " has " + std::to_string(i) + " values, expected " +
                        std::to_string(count));
    }
    double v = 0;
    NumberError e = parse_double(tok, &v);
    if (e == NumberError::kNotFinite) return cur_.error("non-finite value " + quote_token(tok) + " for bone " + quote_token(name));
    if (e != NumberError::kOk) return cur_.error("not a number: " + quote_token(tok) + " for bone " + quote_token(name));
    if (std::fabs(v) > limits_.max_abs_value)
      return cur_.error("value " + quote_token(tok) + " for bone " + quote_token(name) + " is beyond +-" +
                        bound_text(limits_.max_abs_value));
    row_[targets[i].column] = (targets[i].is_angle && !degrees_) ? v * kRadToDeg : v;
  }
  if (!cur_.at_line_end() && *cur_.pos() != '#') {
    return cur_.error("bone " + quote_token(name) + " has more than " + std::to_string(count) + " values");
  }
  return Status::OK();
}

}  // namespace

Result<Motion> parse_asf_amc(std::string_view asf_text, std::string_view amc_text, std::string_view asf_name,
                             std::string_view amc_name, const ReaderLimits& limits) {
  Result<AsfSkeleton> skeleton = parse_asf(asf_text, asf_name, limits);
  if (!skeleton.ok()) return skeleton.status();
  // Like the BVH reader: a skeleton without a single degree of freedom has
  // no motion to store (and no BVH to export).
  if (skeleton->motion.channel_count == 0)
    return Status::InvalidArgument(std::string(asf_name) + ": the skeleton declares no degrees of freedom");
  amc_text = without_utf8_bom(amc_text);
  const std::optional<std::string> amc_lf = lone_cr_as_newline(amc_text);
  MOCAPDB_RETURN_IF_ERROR(
      AmcParser(&skeleton.value(), amc_lf ? std::string_view(*amc_lf) : amc_text, amc_name, asf_name, limits).run());
  return std::move(skeleton.value().motion);
}

Result<Motion> read_asf_amc_files(const std::filesystem::path& asf, const std::filesystem::path& amc,
                                  const ReaderLimits& limits) {
  Result<std::string> asf_text = read_file_text(asf, limits.max_file_bytes);
  if (!asf_text.ok()) return asf_text.status();
  Result<std::string> amc_text = read_file_text(amc, limits.max_file_bytes);
  if (!amc_text.ok()) return amc_text.status();
  return parse_asf_amc(*asf_text, *amc_text, asf.string(), amc.string(), limits);
}

Result<std::filesystem::path> find_asf_for_amc(const std::filesystem::path& amc) {
  namespace fs = std::filesystem;
  fs::path dir = amc.parent_path().empty() ? fs::path(".") : amc.parent_path();
  const std::string amc_stem = amc.stem().string();
  std::error_code ec;
  fs::directory_iterator it(dir, ec);
  if (ec) return Status::IOError(dir.string() + ": cannot list folder: " + ec.message());
  std::optional<fs::path> best;
  std::size_t best_len = 0;
  for (; it != fs::directory_iterator(); it.increment(ec)) {
    const fs::path& p = it->path();
    std::string ext = p.extension().string();
    for (char& c : ext) c = static_cast<char>(c >= 'A' && c <= 'Z' ? c + 32 : c);
    if (ext != ".asf" || !it->is_regular_file(ec)) continue;
    std::string stem = p.stem().string();
    if (stem.empty() || amc_stem.compare(0, stem.size(), stem) != 0) continue;
    if (!best || stem.size() > best_len || (stem.size() == best_len && p < *best)) {
      best = p;
      best_len = stem.size();
    }
  }
  if (ec) return Status::IOError(dir.string() + ": cannot list folder: " + ec.message());
  if (!best) {
    return Status::NotFound(amc.string() + ": no .asf file in " + dir.string() + " whose name is a prefix of '" +
                            amc_stem + "' (name the skeleton explicitly)");
  }
  return *best;
}

}  // namespace mocapdb::io
