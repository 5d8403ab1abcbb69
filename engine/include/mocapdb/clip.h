// Clip metadata as the API returns it. Plain values; copy freely.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace mocapdb {

using ClipId = std::uint64_t;  // assigned by the database, never reused

struct ClipInfo {
  ClipId id = 0;
  std::string name;      // file stem
  std::string source;    // path given at import
  std::string format;    // "bvh" | "asf/amc"
  double fps = 0;        // of the source file
  std::uint64_t frames = 0;
  std::uint32_t joints = 0;
  std::uint64_t checksum = 0;
  std::string convention;  // joint-name table that mapped it
  double height_m = 0;
  std::int64_t imported_unix = 0;
  std::map<std::string, std::string> tags;
  // The mapping made at import: for each of the 16 canonical joints (root,
  // chest, neck, head, left shoulder/elbow/wrist, right ..., left hip/knee/
  // ankle, right ...), the index of the source file's joint (file order) it
  // was mapped from. Empty for clips imported by builds that did not store it.
  std::vector<std::uint32_t> joint_map;
  // Embedding state: 0 when no model exists yet.
  std::uint32_t model_version = 0;
  std::uint32_t embedded_frames = 0;
  float residual_mean = 0;  // out-of-sample extension residual (drift measure)
};

}  // namespace mocapdb
