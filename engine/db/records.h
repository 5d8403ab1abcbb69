// Encoding and decoding of every stored record (FlatBuffers + storage blobs).
// Decoders verify the FlatBuffer, bound every count and check blob
// checksums; a failure is Corruption naming `context` (e.g. "clips/42").
// Pure functions over bytes: no transactions here.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "engine/io/motion.h"
#include "engine/skeleton/joint_mapping.h"
#include "mocapdb/clip.h"
#include "mocapdb/status.h"

namespace mocapdb::db {

// LMDB hands out values only 2-byte aligned; FlatBuffers (and the doubles
// inside) need 8. Holds `bytes` as given when aligned, else an aligned copy,
// for the duration of one decode.
class AlignedBytes {
 public:
  explicit AlignedBytes(std::string_view bytes) {
    if (reinterpret_cast<std::uintptr_t>(bytes.data()) % 8 == 0) {
      view_ = bytes;
      return;
    }
    copy_.resize((bytes.size() + 7) / 8);
    if (!bytes.empty()) std::memcpy(copy_.data(), bytes.data(), bytes.size());  // empty: data() is null
    view_ = std::string_view(reinterpret_cast<const char*>(copy_.data()), bytes.size());
  }
  std::string_view view() const { return view_; }

 private:
  std::vector<std::uint64_t> copy_;
  std::string_view view_;
};

struct StateRec {
  std::uint64_t next_clip_id = 1, clip_count = 0, generation = 0;
  std::uint32_t model_version = 0, index_version = 0;
  std::uint64_t clips_since_index = 0;
  std::uint64_t embedding_epoch = 0;  // +1 per build that rewrites embeddings (refresh_search_state)
};
std::string encode_state(const StateRec&);
Result<StateRec> decode_state(std::string_view bytes);

struct ParamsRec {
  std::uint8_t distance = 0;  // distance::DistanceKind
  double band = 0.1, twed_nu = 0.001, twed_lambda = 1.0;
  std::uint32_t euclidean_length = 32;
  double erp_weight = 0.0, erp_scale = 0.0;  // DTW only (distance::DistanceParams)
};
std::string encode_params(const ParamsRec&);
Result<ParamsRec> decode_params(std::string_view bytes);

std::string encode_format(std::uint32_t version);
Result<std::uint32_t> decode_format(std::string_view bytes);

// ClipRecord <-> ClipInfo (model_version/embedded_frames/residual are not in
// the clip record; they come from the embedding).
std::string encode_clip(const ClipInfo&, std::uint8_t format);
Result<ClipInfo> decode_clip(std::string_view bytes, std::string_view context);
// The clip's stored joint map checked against its motion (Corruption naming
// `context` when it does not fit); nullopt for a clip stored without one.
Result<std::optional<skeleton::JointMapping>> stored_joint_mapping(const ClipInfo&, const io::Motion&,
                                                                   std::string_view context);

// The motion of clip `id` checked against its clip record: frame and joint
// counts, source format, frame rate and the stored joint map (Corruption
// naming motion/<id> or clips/<id>). What verify and salvage trust.
Status check_motion_fits_clip(const ClipInfo& clip, const io::Motion& motion, std::uint64_t id);

std::string encode_motion(const io::Motion&);
Result<io::Motion> decode_motion(std::string_view bytes, std::string_view context);

struct FramesRec {            // features or embeddings: frames x dims float32
  std::uint32_t frames = 0, dims = 0;
  double fps = 0;             // features only
  std::uint32_t model_version = 0;  // embeddings only
  float residual_mean = 0, residual_max = 0;  // embeddings only
  std::vector<float> values;
  std::uint32_t trim_begin = kUnknownTrimBegin;  // embeddings only (ClipInfo::trim_begin)
};
std::string encode_features(const FramesRec&);
Result<FramesRec> decode_features(std::string_view bytes, std::string_view context);
std::string encode_embedding(const FramesRec&);
Result<FramesRec> decode_embedding(std::string_view bytes, std::string_view context);
// The same into `out`, reusing its values' capacity and, when the bytes are
// not 8-byte aligned, align_scratch for their aligned copy: a loop over many
// records allocates only when a record is larger than every one before.
// On error out is not to be used (its values are cleared).
Status decode_embedding_into(std::string_view bytes, std::string_view context, FramesRec& out,
                             std::vector<std::uint64_t>& align_scratch);
// Header fields only (no blob decode): for verify/stats.
Result<FramesRec> peek_embedding(std::string_view bytes, std::string_view context);
// The same into `out`, with decode_embedding_into's alignment scratch.
Status peek_embedding_into(std::string_view bytes, std::string_view context, FramesRec& out,
                           std::vector<std::uint64_t>& align_scratch);

// Byte transposition of 8-byte values (all first bytes, then all second
// bytes, ...): makes float64 channel data compress ~2x better with zstd.
std::vector<std::byte> shuffle8(std::span<const double> values);
void unshuffle8(std::span<const std::byte> bytes, std::span<double> out);

}  // namespace mocapdb::db
