// libFuzzer target: arbitrary ASF text with a fixed AMC motion. If the input
// holds a NUL byte, the bytes after it replace the AMC, so the fuzzer can
// grow matching motions too. Must never crash. Seeds: corpus/asf/.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "engine/io/asf_amc_reader.h"
#include "engine/io/bvh_writer.h"

namespace {
constexpr std::string_view kAmc =
    ":FULLY-SPECIFIED\n:DEGREES\n1\nroot 1 2 3 10 20 30\nhip 4 5 6\nknee 7\n2\nroot 1 2 3 10 20 30\nhip 4 5 6\nknee 7\n";
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  mocapdb::io::ReaderLimits limits;
  limits.max_values = 1 << 22;
  std::string_view input(reinterpret_cast<const char*>(data), size);
  std::string_view asf = input;
  std::string_view amc = kAmc;
  if (std::size_t nul = input.find('\0'); nul != std::string_view::npos) {
    asf = input.substr(0, nul);
    amc = input.substr(nul + 1);
  }
  auto motion = mocapdb::io::parse_asf_amc(asf, amc, "fuzz.asf", "fuzz.amc", limits);
  if (motion.ok() && !mocapdb::io::write_bvh(*motion).ok()) __builtin_trap();
  return 0;
}
