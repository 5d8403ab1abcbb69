// libFuzzer target: query and import tag parameters (engine/db/tag_rules.h):
// "key=value" filters (parse_tag), file-stem patterns (NamePattern compile +
// match) and CSV manifests (Manifest::parse). Input: three parts separated
// by a 0x00 byte — tag or pattern text, a stem to match, a manifest.
// Seeds: corpus/tags/.
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "engine/db/tag_rules.h"

using namespace mocapdb::db;

namespace {
void require(bool ok) {
  if (!ok) __builtin_trap();
}

std::string_view take_part(std::string_view& rest) {
  auto nul = rest.find('\0');
  std::string_view part = rest.substr(0, nul);
  rest = nul == std::string_view::npos ? std::string_view() : rest.substr(nul + 1);
  return part;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string_view rest(reinterpret_cast<const char*>(data), size);
  std::string_view first = take_part(rest), stem = take_part(rest), manifest = rest;
  if (auto tag = parse_tag(first); tag.ok()) require(!tag->first.empty() && tag->second.find('\n') == std::string::npos);
  if (auto pattern = NamePattern::compile(first); pattern.ok() && stem.size() <= 256) {
    auto tags = pattern->match(stem);
    for (const auto& [k, v] : tags) require(!k.empty() && !v.empty());
  }
  if (auto m = Manifest::parse(manifest, "fuzz.csv"); m.ok()) {
    (void)m->lookup(std::string(stem.substr(0, 200)));
  }
  return 0;
}
