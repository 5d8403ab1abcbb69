// libFuzzer target: arbitrary AMC text against a fixed small ASF skeleton.
// Must never crash. Seeds: corpus/amc/.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "engine/io/asf_amc_reader.h"

namespace {
constexpr std::string_view kAsf =
    ":version 1.10\n:name fuzz\n:units\n  mass 1.0\n  length 0.45\n  angle deg\n:root\n"
    "  order TX TY TZ RX RY RZ\n  axis XYZ\n  position 0 0 0\n  orientation 0 0 0\n:bonedata\n"
    "  begin\n    id 1\n    name hip\n    direction 0 -1 0\n    length 2\n    axis 0 0 0 XYZ\n    dof rx ry rz\n  end\n"
    "  begin\n    id 2\n    name knee\n    direction 0 -1 0\n    length 3\n    axis 0 0 30 XYZ\n    dof rx\n  end\n"
    "  begin\n    id 3\n    name spine\n    direction 0 1 0\n    length 4\n    axis 0 0 0 XYZ\n  end\n"
    ":hierarchy\n  begin\n    root hip spine\n    hip knee\n  end\n";
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  mocapdb::io::ReaderLimits limits;
  limits.max_values = 1 << 22;
  std::string_view amc(reinterpret_cast<const char*>(data), size);
  (void)mocapdb::io::parse_asf_amc(kAsf, amc, "fuzz.asf", "fuzz.amc", limits);
  return 0;
}
