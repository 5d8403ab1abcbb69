#include "engine/db/index_store.h"

#include <flatbuffers/flatbuffers.h>

#include <algorithm>
#include <cmath>

#include "engine/db/format.h"
#include "schema/mocapdb_generated.h"
#include "storage/blob.h"
#include "storage/keys.h"

namespace mocapdb::db {
namespace fbs = mocapdb::schema;
namespace {

std::string finish(flatbuffers::FlatBufferBuilder& fb) {
  return std::string(reinterpret_cast<const char*>(fb.GetBufferPointer()), fb.GetSize());
}

template <typename T>
const T* verify_root(std::string_view bytes) {
  flatbuffers::Verifier v(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size());
  if (bytes.size() < 8 || !v.VerifyBuffer<T>(nullptr)) return nullptr;
  return flatbuffers::GetRoot<T>(bytes.data());
}

constexpr std::uint32_t kMaxReferences = 4096;

}  // namespace

distance::DistanceParams to_distance_params(const ParamsRec& p, double band_override) {
  distance::DistanceParams d;
  d.kind = static_cast<distance::DistanceKind>(p.distance);
  d.band = band_override >= 0 ? band_override : p.band;
  d.twed_nu = p.twed_nu;
  d.twed_lambda = p.twed_lambda;
  d.euclidean_length = p.euclidean_length;
  d.erp_weight = p.erp_weight;
  d.erp_scale = p.erp_scale;
  return d;
}

Result<distance::DistanceParams> query_distance_params(const ParamsRec& stored, const QueryParams& q) {
  ParamsRec p = stored;
  if (!q.distance.empty()) {
    auto kind = distance::parse_distance_name(q.distance);
    if (!kind.ok()) return kind.status();
    p.distance = static_cast<std::uint8_t>(*kind);
  }
  if (q.band > 1) return Status::InvalidArgument("band must be in [0, 1]");
  if (std::isnan(q.erp_weight) || q.erp_weight > 1e6)
    return Status::InvalidArgument("erp_weight must be in [0, 1e6] (or -1: the database's)");
  if (q.erp_weight >= 0) {
    if (q.erp_weight > 0 && !(p.erp_scale > 0))
      return Status::InvalidArgument(
          "this database has no ERP scale (built with --erp-weight 0 or by an older build): rebuild with "
          "`mocapdb build --erp-weight W --reindex` to query with an ERP term");
    p.erp_weight = q.erp_weight;
  } else if (q.erp_weight != -1) {
    return Status::InvalidArgument("erp_weight must be >= 0 (or -1: the database's)");
  }
  return to_distance_params(p, q.band);
}

std::string encode_index_record(const IndexState& s) {
  flatbuffers::FlatBufferBuilder fb(4096);
  std::vector<flatbuffers::Offset<fbs::ReferenceRecord>> refs;
  for (const auto& r : s.dri.references)
    refs.push_back(fbs::CreateReferenceRecord(fb, r.clip, r.mu, r.omega, r.benefit, r.active));
  std::vector<flatbuffers::Offset<fbs::SampleQueryRecord>> samples;
  for (const auto& q : s.dri.samples) samples.push_back(fbs::CreateSampleQueryRecordDirect(fb, q.clip, &q.ref_dist));
  const auto& p = s.dri.params;
  auto rv = fb.CreateVector(refs);
  auto sv = fb.CreateVector(samples);
  fbs::IndexRecordBuilder b(fb);
  b.add_version(s.version);
  b.add_model_version(s.model_version);
  b.add_distance(static_cast<std::uint8_t>(s.kind));
  b.add_band(s.dparams.band);
  b.add_references_count(p.references);
  b.add_per_clip_refs(p.per_clip_refs);
  b.add_omega(p.omega);
  b.add_cluster_sample(p.cluster_sample);
  b.add_sample_queries(p.sample_queries);
  b.add_benefit_eps(p.benefit_eps);
  b.add_slack(p.slack);
  b.add_min_benefit(p.min_benefit);
  b.add_seed(p.seed);
  b.add_references(rv);
  b.add_samples(sv);
  b.add_built_unix(s.built_unix);
  b.add_build_clip_count(s.build_clip_count);
  b.add_scale(s.dri.scale);
  b.add_cluster_pool(p.cluster_pool);
  b.add_twed_nu(s.dparams.twed_nu);
  b.add_twed_lambda(s.dparams.twed_lambda);
  b.add_euclidean_length(s.dparams.euclidean_length);
  b.add_hub_neighbors(s.dri.hub_neighbors);
  b.add_hub_fill(s.dri.hub_fill);
  b.add_hub_weight(s.dri.hub_weight);
  b.add_erp_weight(s.dparams.erp_weight);
  b.add_erp_scale(s.dparams.erp_scale);
  fb.Finish(b.Finish());
  return finish(fb);
}

Status decode_index_record(std::string_view raw_bytes, IndexState& s) {
  AlignedBytes aligned(raw_bytes);
  std::string_view bytes = aligned.view();
  auto bad = [](const std::string& what) { return Status::Corruption("index/current: " + what); };
  const auto* r = verify_root<fbs::IndexRecord>(bytes);
  if (!r) return bad("record failed FlatBuffers verification");
  s.version = r->version();
  s.model_version = r->model_version();
  if (r->distance() > static_cast<std::uint8_t>(distance::DistanceKind::kEuclidean)) return bad("unknown distance");
  s.kind = static_cast<distance::DistanceKind>(r->distance());
  s.dparams.kind = s.kind;
  s.dparams.band = r->band();
  s.dparams.twed_nu = r->twed_nu();
  s.dparams.twed_lambda = r->twed_lambda();
  s.dparams.euclidean_length = r->euclidean_length();
  s.dparams.erp_weight = r->erp_weight();
  s.dparams.erp_scale = r->erp_scale();
  if (!(s.dparams.erp_weight >= 0 && s.dparams.erp_weight <= 1e6 && s.dparams.erp_scale >= 0 &&
        s.dparams.erp_scale <= 1e12))
    return bad("erp_weight or erp_scale out of range");
  auto& p = s.dri.params;
  p.references = r->references_count();
  p.per_clip_refs = r->per_clip_refs();
  p.omega = r->omega();
  p.cluster_sample = r->cluster_sample();
  p.cluster_pool = r->cluster_pool();
  p.sample_queries = r->sample_queries();
  p.benefit_eps = r->benefit_eps();
  p.slack = r->slack();
  p.min_benefit = r->min_benefit();
  p.seed = r->seed();
  s.dri.scale = r->scale();
  s.built_unix = r->built_unix();
  s.build_clip_count = r->build_clip_count();
  s.dri.hub_neighbors = r->hub_neighbors();
  s.dri.hub_fill = r->hub_fill();
  s.dri.hub_weight = r->hub_weight();
  if (!(s.dri.hub_fill >= 0) || !std::isfinite(s.dri.hub_fill)) return bad("hub fill negative or not finite");
  if (!(s.dri.hub_weight >= 0 && s.dri.hub_weight < 1)) return bad("hub weight outside [0, 1)");
  if (!r->references() || r->references()->size() > kMaxReferences) return bad("references missing or too many");
  const std::size_t m = r->references()->size();
  s.dri.references.clear();
  for (const auto* ref : *r->references()) {
    index::Reference x;
    x.clip = ref->clip();
    x.mu = ref->mu();
    x.omega = ref->omega();
    x.benefit = ref->benefit();
    x.active = ref->active();
    if (!std::isfinite(x.mu) || !std::isfinite(x.omega)) return bad("non-finite reference mu/omega");
    s.dri.references.push_back(x);
  }
  s.dri.samples.clear();
  if (r->samples())
    for (const auto* q : *r->samples()) {
      index::SampleQuery x;
      x.clip = q->clip();
      if (!q->ref_dist() || q->ref_dist()->size() != m) return bad("sample query distances size");
      x.ref_dist.assign(q->ref_dist()->begin(), q->ref_dist()->end());
      s.dri.samples.push_back(std::move(x));
    }
  s.dri.far.assign(m, {});
  s.dri.near.assign(m, {});
  s.dri.rows.clear();
  return Status::OK();
}

std::string encode_refrow(std::uint32_t index_version, const index::ClipRow& row) {
  flatbuffers::FlatBufferBuilder fb(256);
  fb.Finish(fbs::CreateRefRowRecordDirect(fb, index_version, &row.ref_dist, &row.ref_list, row.hub_radius));
  return finish(fb);
}

Status decode_refrow(std::string_view raw_bytes, std::size_t references, std::string_view context,
                     std::uint32_t* index_version, index::ClipRow& row) {
  AlignedBytes aligned(raw_bytes);
  std::string_view bytes = aligned.view();
  const auto* r = verify_root<fbs::RefRowRecord>(bytes);
  if (!r) return Status::Corruption(std::string(context) + ": record failed FlatBuffers verification");
  if (!r->ref_dist() || (references != 0 && r->ref_dist()->size() != references))
    return Status::Corruption(std::string(context) + ": expected " + std::to_string(references) +
                              " reference distances");
  row.ref_dist.assign(r->ref_dist()->begin(), r->ref_dist()->end());
  row.ref_list.clear();
  if (r->ref_list())
    for (auto j : *r->ref_list()) {
      if (j >= r->ref_dist()->size()) return Status::Corruption(std::string(context) + ": reference list names a missing reference");
      row.ref_list.push_back(j);
    }
  row.hub_radius = r->hub_radius();
  if (!(row.hub_radius >= 0 || row.hub_radius == -1.0f) || !std::isfinite(row.hub_radius))
    return Status::Corruption(std::string(context) + ": hub radius neither >= 0 nor -1 (not measured)");
  if (index_version) *index_version = r->index_version();
  return Status::OK();
}

std::string encode_refseq(const RefSeq& r) {
  flatbuffers::FlatBufferBuilder fb(256 + r.values.size() * 4);
  std::string blob = storage::encode_array<float>(r.values, 1);
  auto b = fb.CreateVector(reinterpret_cast<const std::uint8_t*>(blob.data()), blob.size());
  fb.Finish(fbs::CreateRefSeqRecord(fb, r.clip, r.frames, r.dims, b));
  return finish(fb);
}

Status decode_refseq(std::string_view raw_bytes, std::string_view context, RefSeq& out) {
  AlignedBytes aligned(raw_bytes);
  std::string_view bytes = aligned.view();
  const auto* r = verify_root<fbs::RefSeqRecord>(bytes);
  if (!r) return Status::Corruption(std::string(context) + ": record failed FlatBuffers verification");
  out.clip = r->clip();
  out.frames = r->frames();
  out.dims = r->dims();
  if (out.dims == 0 || out.dims > 4096 || out.frames == 0 || out.frames > (1u << 20))
    return Status::Corruption(std::string(context) + ": bad frames x dims");
  std::string_view blob;
  if (r->values_blob()) blob = {reinterpret_cast<const char*>(r->values_blob()->data()), r->values_blob()->size()};
  MOCAPDB_RETURN_IF_ERROR(storage::decode_array<float>(blob, std::uint64_t{out.frames} * out.dims, out.values, context));
  if (out.values.size() != std::size_t{out.frames} * out.dims)
    return Status::Corruption(std::string(context) + ": values size disagrees with frames x dims");
  return Status::OK();
}

Status load_index_header(const storage::ReadTxn& txn, const Tables& t, IndexState& out) {
  auto rec = txn.get(t.index, kIndexCurrent);
  if (!rec.ok()) return rec.status();
  MOCAPDB_RETURN_IF_ERROR(decode_index_record(*rec, out));
  out.refs.assign(out.dri.references.size(), {});
  for (std::size_t j = 0; j < out.refs.size(); ++j) {
    std::string context = "refseq/" + std::to_string(j);
    auto v = txn.get(t.refseq, storage::encode_u32(static_cast<std::uint32_t>(j)));
    if (!v.ok()) return v.status().IsNotFound() ? Status::Corruption(context + ": missing") : v.status();
    MOCAPDB_RETURN_IF_ERROR(decode_refseq(*v, context, out.refs[j]));
  }
  return Status::OK();
}

namespace {

Status load_set(const storage::ReadTxn& txn, storage::Table table, std::string_view name,
                std::vector<std::vector<ClipId>>& sets) {
  auto c = txn.cursor(table);
  for (bool ok = c.first(); ok; ok = c.next()) {
    auto ref = storage::decode_u32(c.key());
    auto clip = storage::decode_u64(c.value());
    if (!ref.ok() || !clip.ok() || *ref >= sets.size())
      return Status::Corruption(std::string(name) + ": bad entry");
    sets[*ref].push_back(*clip);  // DUPSORT yields values in byte order == numeric order
  }
  return c.status();
}

}  // namespace

Status load_index_rows(const storage::ReadTxn& txn, const Tables& t, IndexState& out) {
  MOCAPDB_RETURN_IF_ERROR(load_index_header(txn, t, out));
  const std::size_t m = out.dri.references.size();
  auto c = txn.cursor(t.refdist);
  for (bool ok = c.first(); ok; ok = c.next()) {
    auto id = storage::decode_u64(c.key());
    if (!id.ok()) return Status::Corruption("refdist: bad key");
    MOCAPDB_RETURN_IF_ERROR(c.value_status());
    index::ClipRow row;
    row.clip = *id;
    std::uint32_t version = 0;
    MOCAPDB_RETURN_IF_ERROR(decode_refrow(c.value(), m, "refdist/" + std::to_string(*id), &version, row));
    if (version != out.version) continue;  // stale rows never answer queries (verify reports them)
    out.dri.rows.push_back(std::move(row));
  }
  return c.status();
}

Status load_index_sets(const storage::ReadTxn& txn, const Tables& t, IndexState& out) {
  const std::size_t m = out.dri.references.size();
  out.dri.far.assign(m, {});
  out.dri.near.assign(m, {});
  MOCAPDB_RETURN_IF_ERROR(load_set(txn, t.far, "far", out.dri.far));
  return load_set(txn, t.near, "near", out.dri.near);
}

Status load_index_full(const storage::ReadTxn& txn, const Tables& t, IndexState& out) {
  MOCAPDB_RETURN_IF_ERROR(load_index_rows(txn, t, out));
  return load_index_sets(txn, t, out);
}

void derive_sets(index::DriIndex& dri) {
  const std::size_t m = dri.references.size();
  dri.far.assign(m, {});
  dri.near.assign(m, {});
  for (const index::ClipRow& row : dri.rows) {
    for (std::size_t j = 0; j < m; ++j) {
      if (index::in_far(dri.references[j], row.ref_dist[j])) dri.far[j].push_back(row.clip);
      if (index::in_near(dri.references[j], row.ref_dist[j])) dri.near[j].push_back(row.clip);
    }
  }
}

Status index_insert_row(storage::WriteTxn& txn, const Tables& t, const IndexState& s, const index::ClipRow& row) {
  std::string key = storage::encode_u64(row.clip);
  MOCAPDB_RETURN_IF_ERROR(txn.put(t.refdist, key, encode_refrow(s.version, row)));
  for (std::size_t j = 0; j < s.dri.references.size(); ++j) {
    std::string ref = storage::encode_u32(static_cast<std::uint32_t>(j));
    const auto& r = s.dri.references[j];
    if (index::in_far(r, row.ref_dist[j])) MOCAPDB_RETURN_IF_ERROR(txn.put(t.far, ref, key));
    if (index::in_near(r, row.ref_dist[j])) MOCAPDB_RETURN_IF_ERROR(txn.put(t.near, ref, key));
  }
  return Status::OK();
}

Status index_remove_row(storage::WriteTxn& txn, const Tables& t, IndexState& s, ClipId clip) {
  std::string key = storage::encode_u64(clip);
  auto v = txn.get(t.refdist, key);
  if (v.ok()) {
    index::ClipRow row;
    MOCAPDB_RETURN_IF_ERROR(decode_refrow(*v, s.dri.references.size(), "refdist/" + std::to_string(clip), nullptr, row));
    for (std::size_t j = 0; j < s.dri.references.size(); ++j) {
      std::string ref = storage::encode_u32(static_cast<std::uint32_t>(j));
      // Delete from both sets regardless of the stored distance: robust to a stale row.
      Status a = txn.del_dup(t.far, ref, key), b = txn.del_dup(t.near, ref, key);
      if (!a.ok() && !a.IsNotFound()) return a;
      if (!b.ok() && !b.IsNotFound()) return b;
    }
    MOCAPDB_RETURN_IF_ERROR(txn.del(t.refdist, key));
  } else if (!v.status().IsNotFound()) {
    return v.status();
  }
  bool changed = false;
  for (auto& r : s.dri.references)
    if (r.clip == clip && r.active) {
      r.active = false;  // its refseq stays until the next rebuild
      changed = true;
    }
  auto& samples = s.dri.samples;
  auto before = samples.size();
  samples.erase(std::remove_if(samples.begin(), samples.end(), [&](const auto& q) { return q.clip == clip; }),
                samples.end());
  if (changed || samples.size() != before)
    MOCAPDB_RETURN_IF_ERROR(txn.put(t.index, kIndexCurrent, encode_index_record(s)));
  return Status::OK();
}

Status write_index(storage::WriteTxn& txn, const Tables& t, const IndexState& s) {
  for (auto table : {t.refdist, t.far, t.near, t.refseq, t.index}) MOCAPDB_RETURN_IF_ERROR(txn.clear(table));
  MOCAPDB_RETURN_IF_ERROR(txn.put(t.index, kIndexCurrent, encode_index_record(s)));
  for (std::size_t j = 0; j < s.refs.size(); ++j)
    MOCAPDB_RETURN_IF_ERROR(txn.put(t.refseq, storage::encode_u32(static_cast<std::uint32_t>(j)), encode_refseq(s.refs[j])));
  for (const auto& row : s.dri.rows)
    MOCAPDB_RETURN_IF_ERROR(txn.put(t.refdist, storage::encode_u64(row.clip), encode_refrow(s.version, row)));
  for (std::size_t j = 0; j < s.dri.far.size(); ++j) {
    std::string ref = storage::encode_u32(static_cast<std::uint32_t>(j));
    for (ClipId c : s.dri.far[j]) MOCAPDB_RETURN_IF_ERROR(txn.put(t.far, ref, storage::encode_u64(c)));
    for (ClipId c : s.dri.near[j]) MOCAPDB_RETURN_IF_ERROR(txn.put(t.near, ref, storage::encode_u64(c)));
  }
  return Status::OK();
}

}  // namespace mocapdb::db
