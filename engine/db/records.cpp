#include "engine/db/records.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <optional>
#include <flatbuffers/flatbuffers.h>

#include "engine/db/format.h"
#include "schema/mocapdb_generated.h"
#include "storage/blob.h"

namespace mocapdb::db {
namespace fbs = mocapdb::schema;
namespace {

// REQUIRES: bytes 8-byte aligned (see AlignedBytes).
template <typename T>
Result<const T*> verified(std::string_view bytes, std::string_view context) {
  flatbuffers::Verifier::Options opts;
  opts.max_depth = 16;
  opts.max_tables = 1u << 20;
  flatbuffers::Verifier v(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size(), opts);
  if (bytes.size() < 8 || !v.VerifyBuffer<T>(nullptr))
    return Status::Corruption(std::string(context) + ": record failed FlatBuffers verification");
  return flatbuffers::GetRoot<T>(bytes.data());
}

std::string finish(flatbuffers::FlatBufferBuilder& fb) {
  return std::string(reinterpret_cast<const char*>(fb.GetBufferPointer()), fb.GetSize());
}

std::string_view as_view(const flatbuffers::Vector<std::uint8_t>* v) {
  if (!v) return {};
  return {reinterpret_cast<const char*>(v->data()), v->size()};
}

flatbuffers::Offset<flatbuffers::Vector<std::uint8_t>> blob(flatbuffers::FlatBufferBuilder& fb,
                                                            const std::string& bytes) {
  return fb.CreateVector(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size());
}

template <std::size_t N>
bool copy_fixed(const flatbuffers::Vector<double>* v, std::array<double, N>& out) {
  if (!v || v->size() != N) return false;
  // memcpy: the verifier checks vector alignment to 4 bytes only (see embedding_model.cpp).
  std::memcpy(out.data(), v->Data(), N * sizeof(double));
  return true;
}

}  // namespace

std::string encode_state(const StateRec& s) {
  flatbuffers::FlatBufferBuilder fb(128);
  fb.Finish(fbs::CreateStateRecord(fb, s.next_clip_id, s.clip_count, s.generation, s.model_version, s.index_version,
                                   s.clips_since_index, s.embedding_epoch));
  return finish(fb);
}

Result<StateRec> decode_state(std::string_view raw_bytes) {
  AlignedBytes aligned(raw_bytes);
  std::string_view bytes = aligned.view();
  auto r = verified<fbs::StateRecord>(bytes, "meta/state");
  if (!r.ok()) return r.status();
  const auto* p = *r;
  StateRec s;
  s.next_clip_id = p->next_clip_id();
  s.clip_count = p->clip_count();
  s.generation = p->generation();
  s.model_version = p->model_version();
  s.index_version = p->index_version();
  s.clips_since_index = p->clips_since_index();
  s.embedding_epoch = p->embedding_epoch();
  if (s.next_clip_id == 0) return Status::Corruption("meta/state: next_clip_id is 0");
  return s;
}

std::string encode_params(const ParamsRec& p) {
  flatbuffers::FlatBufferBuilder fb(128);
  fb.Finish(fbs::CreateParamsRecord(fb, p.distance, p.band, p.twed_nu, p.twed_lambda, p.euclidean_length, p.erp_weight,
                                    p.erp_scale));
  return finish(fb);
}

Result<ParamsRec> decode_params(std::string_view raw_bytes) {
  AlignedBytes aligned(raw_bytes);
  std::string_view bytes = aligned.view();
  auto r = verified<fbs::ParamsRecord>(bytes, "meta/params");
  if (!r.ok()) return r.status();
  ParamsRec p;
  p.distance = (*r)->distance();
  p.band = (*r)->band();
  p.twed_nu = (*r)->twed_nu();
  p.twed_lambda = (*r)->twed_lambda();
  p.euclidean_length = (*r)->euclidean_length();
  p.erp_weight = (*r)->erp_weight();
  p.erp_scale = (*r)->erp_scale();
  if (!(p.band >= 0 && p.band <= 1)) return Status::Corruption("meta/params: band out of [0,1]");
  if (!(p.erp_weight >= 0 && p.erp_weight <= 1e6 && p.erp_scale >= 0 && p.erp_scale <= 1e12))
    return Status::Corruption("meta/params: erp_weight or erp_scale out of range");
  if (p.euclidean_length == 0 || p.euclidean_length > 100000)
    return Status::Corruption("meta/params: euclidean_length out of range");
  return p;
}

std::string encode_format(std::uint32_t version) {
  flatbuffers::FlatBufferBuilder fb(64);
  fb.Finish(fbs::CreateFormatRecordDirect(fb, version, "mocapdb"));
  return finish(fb);
}

Result<std::uint32_t> decode_format(std::string_view raw_bytes) {
  AlignedBytes aligned(raw_bytes);
  std::string_view bytes = aligned.view();
  auto r = verified<fbs::FormatRecord>(bytes, "meta/format");
  if (!r.ok()) return r.status();
  return (*r)->version();
}

std::string encode_clip(const ClipInfo& c, std::uint8_t format) {
  flatbuffers::FlatBufferBuilder fb(512);
  // Strings by length, not c_str(): names and tags are input bytes and may
  // hold a NUL, which the *Direct helpers would silently cut (fuzz finding).
  std::vector<flatbuffers::Offset<fbs::Tag>> tags;
  for (const auto& [k, v] : c.tags) tags.push_back(fbs::CreateTag(fb, fb.CreateString(k), fb.CreateString(v)));
  auto name = fb.CreateString(c.name), source = fb.CreateString(c.source);
  auto tag_vector = fb.CreateVector(tags);
  auto convention = fb.CreateString(c.convention);
  // No field at all for a clip without a map, as older builds wrote it.
  flatbuffers::Offset<flatbuffers::Vector<std::uint32_t>> joint_map;
  if (!c.joint_map.empty()) joint_map = fb.CreateVector(c.joint_map);
  fb.Finish(fbs::CreateClipRecord(fb, c.id, name, source, format, c.fps, c.frames, c.joints, c.checksum, tag_vector,
                                  convention, c.height_m, c.imported_unix, joint_map));
  return finish(fb);
}

Result<ClipInfo> decode_clip(std::string_view raw_bytes, std::string_view context) {
  AlignedBytes aligned(raw_bytes);
  std::string_view bytes = aligned.view();
  auto r = verified<fbs::ClipRecord>(bytes, context);
  if (!r.ok()) return r.status();
  const auto* p = *r;
  ClipInfo c;
  c.id = p->id();
  c.name = p->name() ? p->name()->str() : "";
  c.source = p->source() ? p->source()->str() : "";
  c.format = p->format() == static_cast<std::uint8_t>(io::SourceFormat::kAsfAmc) ? "asf/amc" : "bvh";
  c.fps = p->fps();
  c.frames = p->frames();
  c.joints = p->joints();
  c.checksum = p->checksum();
  c.convention = p->convention() ? p->convention()->str() : "";
  c.height_m = p->height_m();
  c.imported_unix = p->imported_unix();
  if (p->tags())
    for (const auto* t : *p->tags()) {
      if (!t->key() || !t->value()) return Status::Corruption(std::string(context) + ": tag without key or value");
      c.tags[t->key()->str()] = t->value()->str();
    }
  if (const auto* map = p->joint_map()) {
    if (map->size() != static_cast<std::size_t>(skeleton::kCanonicalJointCount))
      return Status::Corruption(std::string(context) + ": joint map has " + std::to_string(map->size()) +
                                " entries, not " + std::to_string(skeleton::kCanonicalJointCount));
    c.joint_map.assign(map->begin(), map->end());
    for (std::uint32_t j : c.joint_map)
      if (j >= c.joints)
        return Status::Corruption(std::string(context) + ": joint map names joint " + std::to_string(j) + " of " +
                                  std::to_string(c.joints));
  }
  return c;
}

Result<std::optional<skeleton::JointMapping>> stored_joint_mapping(const ClipInfo& c, const io::Motion& motion,
                                                                   std::string_view context) {
  if (c.joint_map.empty()) return std::optional<skeleton::JointMapping>();
  skeleton::JointMapping mapping;
  if (c.joint_map.size() != mapping.joint_index.size())
    return Status::Corruption(std::string(context) + ": joint map has " + std::to_string(c.joint_map.size()) +
                              " entries");
  std::copy(c.joint_map.begin(), c.joint_map.end(), mapping.joint_index.begin());
  mapping.convention = c.convention;
  // check_mapping's message starts with the name it is given.
  if (Status s = skeleton::check_mapping(motion, mapping, std::string(context) + ": the stored joint map does not fit its motion");
      !s.ok())
    return Status::Corruption(s.message());
  return std::optional<skeleton::JointMapping>(std::move(mapping));
}

std::vector<std::byte> shuffle8(std::span<const double> values) {
  std::vector<std::byte> out(values.size() * 8);
  const auto* src = reinterpret_cast<const std::byte*>(values.data());
  const std::size_t n = values.size();
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t b = 0; b < 8; ++b) out[b * n + i] = src[i * 8 + b];
  return out;
}

void unshuffle8(std::span<const std::byte> bytes, std::span<double> out) {
  auto* dst = reinterpret_cast<std::byte*>(out.data());
  const std::size_t n = out.size();
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t b = 0; b < 8; ++b) dst[i * 8 + b] = bytes[b * n + i];
}

Status check_motion_fits_clip(const ClipInfo& c, const io::Motion& m, std::uint64_t id) {
  const std::string ctx = "motion/" + std::to_string(id);
  if (m.frame_count != c.frames) return Status::Corruption(ctx + ": frame count disagrees with the clip record");
  // The clip record's scalars are not checksummed in older files: cross-check what the motion knows.
  if (m.joints.size() != c.joints) return Status::Corruption(ctx + ": joint count disagrees with clips/" + std::to_string(id));
  if (c.format != (m.format == io::SourceFormat::kAsfAmc ? "asf/amc" : "bvh"))
    return Status::Corruption(ctx + ": source format disagrees with clips/" + std::to_string(id));
  if (!(std::abs(m.fps() - c.fps) <= 1e-9 * std::max(1.0, c.fps)))
    return Status::Corruption(ctx + ": frame rate disagrees with clips/" + std::to_string(id));
  return stored_joint_mapping(c, m, "clips/" + std::to_string(id)).status();
}

std::string encode_motion(const io::Motion& m) {
  flatbuffers::FlatBufferBuilder fb(1024 + m.values.size() * 4);
  std::vector<flatbuffers::Offset<fbs::JointRecord>> joints;
  for (const auto& j : m.joints) {
    std::vector<std::uint8_t> ch;
    for (auto c : j.channels) ch.push_back(static_cast<std::uint8_t>(c));
    std::vector<double> off(j.offset.begin(), j.offset.end()), pre(j.pre_rotation.begin(), j.pre_rotation.end()),
        end(j.end_site.begin(), j.end_site.end());
    auto name = fb.CreateString(j.name);  // by length: a NUL in a name is kept
    joints.push_back(fbs::CreateJointRecord(fb, name, j.parent, fb.CreateVector(off), fb.CreateVector(pre),
                                            fb.CreateVector(ch), j.channel_begin, j.has_end_site, fb.CreateVector(end)));
  }
  auto shuffled = shuffle8(std::span<const double>(m.values));
  std::string values = storage::encode_blob(shuffled, 3);
  auto jv = fb.CreateVector(joints);
  auto vb = blob(fb, values);
  fb.Finish(fbs::CreateMotionRecord(fb, static_cast<std::uint8_t>(m.format), jv, m.channel_count, m.frame_count,
                                    m.frame_time, m.metres_per_unit, vb));
  return finish(fb);
}

Result<io::Motion> decode_motion(std::string_view raw_bytes, std::string_view context) {
  AlignedBytes aligned(raw_bytes);
  std::string_view bytes = aligned.view();
  auto r = verified<fbs::MotionRecord>(bytes, context);
  if (!r.ok()) return r.status();
  const auto* p = *r;
  auto bad = [&](const std::string& what) { return Status::Corruption(std::string(context) + ": " + what); };
  io::Motion m;
  m.format = static_cast<io::SourceFormat>(p->format());
  if (p->format() > 1) return bad("unknown source format");
  m.channel_count = p->channel_count();
  m.frame_count = p->frame_count();
  m.frame_time = p->frame_time();
  m.metres_per_unit = p->metres_per_unit();
  if (!(m.frame_time > 0) || !p->joints() || p->joints()->size() == 0) return bad("bad motion header");
  std::uint32_t channels_seen = 0;
  for (const auto* j : *p->joints()) {
    io::JointDef d;
    d.name = j->name() ? j->name()->str() : "";
    d.parent = j->parent();
    if (d.parent >= static_cast<std::int32_t>(m.joints.size()) || (m.joints.empty() != (d.parent < 0)))
      return bad("joint " + d.name + ": bad parent");
    if (!copy_fixed(j->offset(), d.offset) || !copy_fixed(j->pre_rotation(), d.pre_rotation) ||
        !copy_fixed(j->end_site(), d.end_site))
      return bad("joint " + d.name + ": bad vector sizes");
    if (j->channels())
      for (auto c : *j->channels()) {
        if (c > static_cast<std::uint8_t>(io::Channel::kZrotation)) return bad("joint " + d.name + ": bad channel");
        d.channels.push_back(static_cast<io::Channel>(c));
      }
    d.channel_begin = j->channel_begin();
    if (d.channel_begin != channels_seen) return bad("joint " + d.name + ": channel layout");
    channels_seen += static_cast<std::uint32_t>(d.channels.size());
    d.has_end_site = j->has_end_site();
    m.joints.push_back(std::move(d));
  }
  if (channels_seen != m.channel_count) return bad("channel count disagrees with joints");
  if (m.channel_count && m.frame_count > kMaxStoredValues / m.channel_count) return bad("absurd frame count");
  std::uint64_t n = m.frame_count * m.channel_count;
  std::vector<std::byte> raw;
  MOCAPDB_RETURN_IF_ERROR(storage::decode_blob(as_view(p->values_blob()), n * 8, raw, context));
  if (raw.size() != n * 8) return bad("values blob size disagrees with frames x channels");
  m.values.resize(n);
  unshuffle8(raw, m.values);
  return m;
}

namespace {

// Fills f's shape and (decode_values) its values, reusing f.values' capacity.
Status frames_common_into(std::uint32_t frames, std::uint32_t dims, const flatbuffers::Vector<std::uint8_t>* b,
                          std::string_view context, bool decode_values, FramesRec& f) {
  f.frames = frames;
  f.dims = dims;
  f.values.clear();
  if (dims == 0 || dims > 4096 || static_cast<std::uint64_t>(frames) * dims > kMaxStoredFloats)
    return Status::Corruption(std::string(context) + ": bad frames x dims");
  if (!decode_values) return Status::OK();
  MOCAPDB_RETURN_IF_ERROR(
      storage::decode_array<float>(as_view(b), static_cast<std::uint64_t>(frames) * dims, f.values, context));
  if (f.values.size() != static_cast<std::size_t>(frames) * dims) {
    f.values.clear();
    return Status::Corruption(std::string(context) + ": values size disagrees with frames x dims");
  }
  return Status::OK();
}

Result<FramesRec> frames_common(std::uint32_t frames, std::uint32_t dims, const flatbuffers::Vector<std::uint8_t>* b,
                                std::string_view context, bool decode_values) {
  FramesRec f;
  MOCAPDB_RETURN_IF_ERROR(frames_common_into(frames, dims, b, context, decode_values, f));
  return f;
}

}  // namespace

std::string encode_features(const FramesRec& f) {
  flatbuffers::FlatBufferBuilder fb(256 + f.values.size() * 2);
  std::string values = storage::encode_array<float>(f.values, 3);
  auto vb = blob(fb, values);
  fb.Finish(fbs::CreateFeatureRecord(fb, f.frames, f.dims, f.fps, vb));
  return finish(fb);
}

Result<FramesRec> decode_features(std::string_view raw_bytes, std::string_view context) {
  AlignedBytes aligned(raw_bytes);
  std::string_view bytes = aligned.view();
  auto r = verified<fbs::FeatureRecord>(bytes, context);
  if (!r.ok()) return r.status();
  auto f = frames_common((*r)->frames(), (*r)->dims(), (*r)->values_blob(), context, true);
  if (f.ok()) f->fps = (*r)->fps();
  return f;
}

std::string encode_embedding(const FramesRec& f) {
  flatbuffers::FlatBufferBuilder fb(256 + f.values.size() * 4);
  std::string values = storage::encode_array<float>(f.values, 1);
  auto vb = blob(fb, values);
  fb.Finish(fbs::CreateEmbeddingRecord(fb, f.model_version, f.frames, f.dims, vb, f.residual_mean, f.residual_max,
                                       f.trim_begin));
  return finish(fb);
}

static Status embedding_impl(std::string_view raw_bytes, std::string_view context, bool values, FramesRec& f,
                             std::vector<std::uint64_t>* align_scratch) {
  f.values.clear();
  std::string_view bytes = raw_bytes;
  std::optional<AlignedBytes> aligned;
  if (reinterpret_cast<std::uintptr_t>(raw_bytes.data()) % 8 != 0) {
    if (align_scratch != nullptr) {  // the caller's buffer, kept between records
      align_scratch->resize((raw_bytes.size() + 7) / 8);
      if (!raw_bytes.empty()) std::memcpy(align_scratch->data(), raw_bytes.data(), raw_bytes.size());
      bytes = std::string_view(reinterpret_cast<const char*>(align_scratch->data()), raw_bytes.size());
    } else {
      bytes = aligned.emplace(raw_bytes).view();
    }
  }
  auto r = verified<fbs::EmbeddingRecord>(bytes, context);
  if (!r.ok()) return r.status();
  MOCAPDB_RETURN_IF_ERROR(frames_common_into((*r)->frames(), (*r)->dims(), (*r)->values_blob(), context, values, f));
  f.model_version = (*r)->model_version();
  f.residual_mean = (*r)->residual_mean();
  f.residual_max = (*r)->residual_max();
  f.trim_begin = (*r)->trim_begin();
  return Status::OK();
}

Result<FramesRec> decode_embedding(std::string_view bytes, std::string_view context) {
  FramesRec f;
  MOCAPDB_RETURN_IF_ERROR(embedding_impl(bytes, context, true, f, nullptr));
  return f;
}
Status decode_embedding_into(std::string_view bytes, std::string_view context, FramesRec& out,
                             std::vector<std::uint64_t>& align_scratch) {
  return embedding_impl(bytes, context, true, out, &align_scratch);
}
Result<FramesRec> peek_embedding(std::string_view bytes, std::string_view context) {
  FramesRec f;
  MOCAPDB_RETURN_IF_ERROR(embedding_impl(bytes, context, false, f, nullptr));
  return f;
}
Status peek_embedding_into(std::string_view bytes, std::string_view context, FramesRec& out,
                           std::vector<std::uint64_t>& align_scratch) {
  return embedding_impl(bytes, context, false, out, &align_scratch);
}

}  // namespace mocapdb::db
