#include "engine/io/motion_reader.h"

#include <string>

#include "engine/io/asf_amc_reader.h"
#include "engine/io/bvh_reader.h"

namespace mocapdb::io {
namespace {

std::string lower_extension(const std::filesystem::path& path) {
  std::string ext = path.extension().string();
  for (char& c : ext) c = static_cast<char>(c >= 'A' && c <= 'Z' ? c + 32 : c);
  return ext;
}

}  // namespace

bool is_motion_file(const std::filesystem::path& path) {
  std::string ext = lower_extension(path);
  return ext == ".bvh" || ext == ".amc";
}

Result<Motion> read_motion_file(const std::filesystem::path& path,
                                const std::optional<std::filesystem::path>& asf_override,
                                const ReaderLimits& limits) {
  std::string ext = lower_extension(path);
  if (ext == ".bvh") return read_bvh_file(path, limits);
  if (ext == ".amc") {
    if (asf_override) return read_asf_amc_files(*asf_override, path, limits);
    Result<std::filesystem::path> asf = find_asf_for_amc(path);
    if (!asf.ok()) return asf.status();
    return read_asf_amc_files(*asf, path, limits);
  }
  if (ext == ".asf") {
    return Status::InvalidArgument(path.string() + ": an .asf file is a skeleton, not a clip; import its .amc motions");
  }
  return Status::NotSupported(path.string() + ": unknown motion file type (expected .bvh or .amc)");
}

}  // namespace mocapdb::io
