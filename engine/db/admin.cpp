// stats, verify, dump: the administrator's views of the stored records.
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <set>

#include "engine/db/database_impl.h"
#include "engine/db/format.h"
#include "storage/keys.h"

namespace mocapdb::db {
using json = nlohmann::ordered_json;
namespace {

// Every byte (dump --raw promises the value as stored, its seal at the end included).
std::string hex(std::string_view bytes) {
  static const char* digits = "0123456789abcdef";
  std::string out;
  out.reserve(2 * bytes.size());
  for (char b : bytes) {
    auto c = static_cast<unsigned char>(b);
    out += digits[c >> 4];
    out += digits[c & 15];
  }
  return out;
}

// Keys shown as numbers for the numeric tables, else as text.
json key_json(std::string_view table, std::string_view key) {
  if (key.size() == 8 && table != table::kMeta && table != table::kTags) return storage::load_u64_be(key);
  if (key.size() == 4 && table != table::kMeta && table != table::kTags) return storage::load_u32_be(key);
  return json(std::string(key));
}

json clip_json(const ClipInfo& c) {
  return json{{"id", c.id},          {"name", c.name},       {"source", c.source},   {"format", c.format},
              {"fps", c.fps},        {"frames", c.frames},   {"joints", c.joints},   {"checksum", c.checksum},
              {"convention", c.convention}, {"height_m", c.height_m}, {"imported_unix", c.imported_unix},
              {"tags", c.tags}, {"joint_map", c.joint_map}};
}

// Decodes one record to JSON (bulk arrays summarised, not printed).
Result<json> decode_value(std::string_view table, std::string_view key, std::string_view value) {
  // Keys are input text (tags): invalid UTF-8 is replaced, never thrown on.
  std::string ctx = std::string(table) + "/" + key_json(table, key).dump(-1, ' ', false, json::error_handler_t::replace);
  if (table == table::kMeta) {
    if (key == kMetaFormat) {
      auto v = decode_format(value);
      if (!v.ok()) return v.status();
      return json{{"version", *v}};
    }
    if (key == kMetaState) {
      auto s = decode_state(value);
      if (!s.ok()) return s.status();
      return json{{"next_clip_id", s->next_clip_id}, {"clip_count", s->clip_count}, {"generation", s->generation},
                  {"model_version", s->model_version}, {"index_version", s->index_version},
                  {"clips_since_index", s->clips_since_index}};
    }
    if (key == kMetaParams) {
      auto p = decode_params(value);
      if (!p.ok()) return p.status();
      return json{{"distance", distance::distance_name(static_cast<distance::DistanceKind>(p->distance))},
                  {"band", p->band}, {"twed_nu", p->twed_nu}, {"twed_lambda", p->twed_lambda},
                  {"euclidean_length", p->euclidean_length}, {"erp_weight", p->erp_weight},
                  {"erp_scale", p->erp_scale}};
    }
    return Status::Corruption(ctx + ": unknown meta key");
  }
  if (table == table::kClips) {
    auto c = decode_clip(value, ctx);
    if (!c.ok()) return c.status();
    return clip_json(*c);
  }
  if (table == table::kChecksums || table == table::kFar || table == table::kNear || table == table::kTags) {
    auto id = storage::decode_u64(value);
    if (!id.ok()) return Status::Corruption(ctx + ": value is not a clip id");
    return json(*id);
  }
  if (table == table::kMotion) {
    auto m = decode_motion(value, ctx);
    if (!m.ok()) return m.status();
    json joints = json::array();
    for (const auto& j : m->joints) joints.push_back({{"name", j.name}, {"parent", j.parent}, {"channels", j.channels.size()}});
    return json{{"format", m->format == io::SourceFormat::kBvh ? "bvh" : "asf/amc"}, {"frames", m->frame_count},
                {"frame_time", m->frame_time}, {"channels", m->channel_count}, {"joints", joints},
                {"values", m->values.size()}};
  }
  if (table == table::kFeatures) {
    auto f = decode_features(value, ctx);
    if (!f.ok()) return f.status();
    return json{{"frames", f->frames}, {"dims", f->dims}, {"fps", f->fps}};
  }
  if (table == table::kEmbeddings) {
    auto e = decode_embedding(value, ctx);
    if (!e.ok()) return e.status();
    return json{{"model_version", e->model_version}, {"frames", e->frames}, {"dims", e->dims},
                {"residual_mean", e->residual_mean}, {"residual_max", e->residual_max},
                {"first_frame", std::vector<float>(e->values.begin(), e->values.begin() + e->dims)}};
  }
  if (table == table::kModels) {
    auto m = EmbeddingModel::decode(value, ctx, 1);
    if (!m.ok()) return m.status();
    json j{{"version", (*m)->version()}, {"method", embed_method_name((*m)->method())}, {"dims", (*m)->dims()},
           {"neighbors", (*m)->spec().neighbors}, {"training_rows", (*m)->training_rows()},
           {"fps", (*m)->spec().features.fps},
           {"weights", {{"positions", (*m)->spec().features.position_weight},
                        {"angles", (*m)->spec().features.angle_weight},
                        {"velocities", (*m)->spec().features.velocity_weight},
                        {"root", (*m)->spec().features.root_weight}}},
           {"speed_normalize", (*m)->spec().speed_normalize},
           {"yaw_smoothing_seconds", (*m)->spec().yaw_smoothing_seconds},
           {"idle_trim", {{"threshold", (*m)->spec().trim.threshold},
                          {"margin_seconds", (*m)->spec().trim.margin_seconds},
                          {"min_frames", (*m)->spec().trim.min_frames}}}};
    if (const auto* lda = (*m)->discriminant()) {
      const auto& d = (*m)->spec().discriminant;
      j["base_dims"] = (*m)->base_dims();
      j["discriminant"] = {{"tag", d.tag},
                           {"dims", lda->dims()},
                           {"classes", d.classes},
                           {"weight", lda->weight()},
                           {"regularization", d.regularization},
                           {"eigenvalues", std::vector<double>(lda->eigenvalues().begin(), lda->eigenvalues().end())}};
    }
    if ((*m)->isomap()) {
      j["eigenvalues"] = std::vector<double>((*m)->isomap()->eigenvalues().begin(), (*m)->isomap()->eigenvalues().end());
      j["knn_radius"] = (*m)->isomap()->knn_radius();
    }
    return j;
  }
  if (table == table::kIndex) {
    IndexState s;
    MOCAPDB_RETURN_IF_ERROR(decode_index_record(value, s));
    json refs = json::array();
    for (const auto& r : s.dri.references)
      refs.push_back({{"clip", r.clip}, {"mu", r.mu}, {"omega", r.omega}, {"benefit", r.benefit}, {"active", r.active}});
    return json{{"version", s.version}, {"model_version", s.model_version},
                {"distance", distance::distance_name(s.kind)}, {"band", s.dparams.band},
                {"erp_weight", s.dparams.erp_weight}, {"erp_scale", s.dparams.erp_scale},
                {"per_clip_refs", s.dri.params.per_clip_refs}, {"slack", s.dri.params.slack}, {"scale", s.dri.scale},
                {"samples", s.dri.samples.size()}, {"hub_neighbors", s.dri.hub_neighbors},
                {"hub_fill", s.dri.hub_fill}, {"hub_weight", s.dri.hub_weight}, {"references", refs}};
  }
  if (table == table::kRefDist) {
    index::ClipRow row;
    std::uint32_t version = 0;
    MOCAPDB_RETURN_IF_ERROR(decode_refrow(value, 0, ctx, &version, row));
    return json{{"index_version", version}, {"ref_dist", row.ref_dist}, {"ref_list", row.ref_list},
                {"hub_radius", row.hub_radius}};
  }
  if (table == table::kRefSeq) {
    RefSeq r;
    MOCAPDB_RETURN_IF_ERROR(decode_refseq(value, ctx, r));
    return json{{"clip", r.clip}, {"frames", r.frames}, {"dims", r.dims}};
  }
  return Status::NotFound("unknown table " + std::string(table));
}

}  // namespace

Status DatabaseImpl::dump(const DumpOptions& options, const std::function<void(std::string_view)>& line) const {
  auto txn = env_->begin_read();
  if (!txn.ok()) return txn.status();
  bool any = false;
  for (const auto& [name, table] : t(*txn).all()) {
    if (!options.table.empty() && options.table != name) continue;
    any = true;
    // Raw: the stored bytes, seal included.
    auto c = txn->cursor(options.raw ? table.with_seal(storage::SealMode::kNone) : table);
    for (bool ok = c.first(); ok; ok = c.next()) {
      json j{{"table", name}, {"key", key_json(name, c.key())}};
      if (options.raw) {
        j["value"] = hex(c.value());
      } else if (!c.value_status().ok()) {
        j["error"] = c.value_status().ToString();
      } else {
        auto v = decode_value(name, c.key(), c.value());
        if (v.ok())
          j["value"] = *v;
        else
          j["error"] = v.status().ToString();
      }
      line(j.dump(-1, ' ', false, json::error_handler_t::replace));
    }
    MOCAPDB_RETURN_IF_ERROR(c.status());
  }
  if (!any) return Status::NotFound("no table named '" + options.table + "'");
  return Status::OK();
}

Result<DatabaseStats> DatabaseImpl::stats() const {
  DatabaseStats out;
  auto env_stats = env_->stats();
  if (!env_stats.ok()) return env_stats.status();
  out.file_bytes = env_stats->file_size;
  out.map_bytes = env_stats->map_size;
  for (const auto& t : env_stats->tables)
    out.tables.push_back({t.name, t.entries, t.depth, t.branch_pages, t.leaf_pages, t.overflow_pages, t.bytes});
  auto txn = env_->begin_read();
  if (!txn.ok()) return txn.status();
  if (auto f = txn->get(t(*txn).meta, kMetaFormat); f.ok())
    if (auto v = decode_format(*f); v.ok()) out.format = *v;
  std::vector<double> residuals;
  const auto count_clip = [&](const ClipInfo& c) {
    out.frames += c.frames;
    if (c.fps > 0) out.seconds_of_motion += static_cast<double>(c.frames) / c.fps;
    for (const auto& [k, v] : c.tags) ++out.tag_counts[k][v];
    if (c.model_version) residuals.push_back(c.residual_mean);
  };
  auto st = search_state(*txn);
  if (!st.ok()) {
    // A damaged embedding or index record: what the clip records and
    // meta/state say, as listing does (clips()), and the problem named.
    if (!st.status().IsCorruption()) return st.status();
    auto state_bytes = txn->get(t(*txn).meta, kMetaState);
    if (!state_bytes.ok()) return st.status();
    auto state = decode_state(*state_bytes);
    if (!state.ok()) return st.status();
    // The same snapshot as the state's counts; damaged clip records named.
    auto listed = clips_in(*txn, {}, &out.damaged_clip_records);
    if (!listed.ok()) return st.status();
    out.search_state_problem = st.status().ToString();
    out.clips = listed->size() + out.damaged_clip_records.size();
    out.generation = state->generation;
    out.model_version = state->model_version;
    out.index_version = state->index_version;
    out.clips_since_index = state->clips_since_index;
    for (const ClipInfo& c : *listed) count_clip(c);
    return out;
  }
  const SearchState& s = **st;
  out.clips = s.clips.size();
  out.generation = s.state.generation;
  out.model_version = s.state.model_version;
  out.index_version = s.state.index_version;
  out.clips_since_index = s.state.clips_since_index;
  out.distance = std::string(distance::distance_name(static_cast<distance::DistanceKind>(s.params.distance)));
  out.erp_weight = s.params.erp_weight;
  out.erp_scale = s.params.erp_scale;
  for (const auto& [id, c] : s.clips) count_clip(c);
  if (!residuals.empty()) {
    std::sort(residuals.begin(), residuals.end());
    auto at = [&](double q) { return residuals[static_cast<std::size_t>(q * static_cast<double>(residuals.size() - 1))]; };
    out.residual_p50 = at(0.5);
    out.residual_p95 = at(0.95);
    out.residual_max = residuals.back();
    // Residual ~1 for frames like the training ones (Isomap: nearest training
    // frame / training kNN radius; PCA: reconstruction error / its training
    // RMS). Far above it, the model no longer covers the data.
    if (out.residual_p95 > 3.0)
      out.drift_advice = "5% of clips lie over 3x the model's training residual: run build --retrain";
    else if (out.clips_since_index > out.clips / 2 && out.index_version)
      out.drift_advice = "over half the clips were added since the index was built: consider build --reindex";
  }
  if (s.index) {
    out.references = static_cast<std::uint32_t>(s.index->dri.references.size());
    out.index_slack = s.index->dri.params.slack;
    out.index_query_frames_lo = s.index->query_frames_lo;
    out.index_query_frames_hi = s.index->query_frames_hi;
    out.hub_neighbors = s.index->dri.hub_neighbors;
    out.hub_weight = s.index->dri.hub_weight;
    if (out.hub_neighbors > 0)
      for (const index::ClipRow& row : s.index->dri.rows) out.clips_without_hub_radius += row.hub_radius < 0;
    double far = 0, near = 0;
    for (std::size_t j = 0; j < s.index->dri.far.size(); ++j) {
      far += static_cast<double>(s.index->dri.far[j].size());
      near += static_cast<double>(s.index->dri.near[j].size());
    }
    if (out.references) {
      out.mean_far_size = far / out.references;
      out.mean_near_size = near / out.references;
    }
  }
  return out;
}

}  // namespace mocapdb::db

namespace mocapdb::db {

Result<UpgradeReport> DatabaseImpl::upgrade(const UpgradeOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  UpgradeReport rep;
  const auto read_format = [&](const storage::ReadTxn& txn) -> Result<std::uint32_t> {
    auto f = txn.get(t(txn).meta, kMetaFormat);
    if (!f.ok()) return f.status().WithContext("meta/format");
    return decode_format(*f);
  };
  const auto finish = [&] {
    rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return rep;
  };
  {
    auto txn = env_->begin_read();
    if (!txn.ok()) return txn.status();
    auto f = read_format(*txn);
    if (!f.ok()) return f.status();
    rep.format_before = rep.format_after = *f;
    if (*f >= kFormatSealed) {  // only checked: every value must carry its seal
      sealed_from(txn->snapshot_id());
      for (const auto& [name, table] : t(*txn).all()) {
        if (table.seal() == storage::SealMode::kNone) continue;
        auto c = txn->cursor(table.with_seal(storage::SealMode::kRequire));
        for (bool ok = c.first(); ok; ok = c.next()) {
          ++rep.records_checked;
          if (!c.value_status().ok()) return c.value_status();
        }
        MOCAPDB_RETURN_IF_ERROR(c.status());
      }
      return finish();
    }
  }
  if (options_.read_only) return Status::FailedPrecondition("database opened read-only");
  // An old record that fails to decode or breaks an invariant is not sealed
  // as it is (it would then read as sound): verify must be clean first (it
  // decodes every record and recomputes the index rows: the upgrade's cost).
  std::uint64_t generation = 0;
  {
    auto txn = env_->begin_read();
    if (!txn.ok()) return txn.status();
    auto st = txn->get(t(*txn).meta, kMetaState);
    if (!st.ok()) return st.status().WithContext("meta/state");
    auto state = decode_state(*st);
    if (!state.ok()) return state.status();
    generation = state->generation;
  }
  auto checked = verify();
  if (!checked.ok()) return checked.status();
  if (!checked->ok())
    return Status::FailedPrecondition("upgrade: verify finds " + std::to_string(checked->problems.size()) +
                                      " problems (first: " + checked->problems.front() +
                                      "); nothing was changed");

  // One pass over a table from the key after `after`: every value is checked
  // (a seal that fails stops the upgrade), those without a seal are put
  // again through the sealing handle, until `batch` record bytes (or the
  // end). Returns whether the table's end was reached.
  struct Pass {
    std::uint64_t checked = 0, sealed = 0;
    std::string last;
    bool at_end = false;
  };
  const auto run_pass = [](storage::WriteTxn& w, const storage::Table& table, std::string_view name,
                           const std::string* after, std::uint64_t batch, Pass& p) -> Status {
    p = Pass{};  // write() reruns its fn after growing a full map
    const storage::Table as_stored = table.with_seal(storage::SealMode::kNone);
    const storage::Table sealing = table.with_seal(storage::SealMode::kRequire);
    std::vector<std::pair<std::string, std::string>> todo;
    std::uint64_t bytes = 0;
    {
      auto c = w.cursor(as_stored);
      bool ok = after ? c.seek(*after) : c.first();
      if (ok && after && c.key() == *after) ok = c.next();
      for (; ok && bytes < batch; ok = c.next()) {
        ++p.checked;
        p.last.assign(c.key());
        auto u = storage::unseal(c.key(), c.value(), storage::SealMode::kAccept, name);
        if (!u.ok()) return u.status();
        if (u->sealed) continue;
        todo.emplace_back(c.key(), c.value());  // copies: put() must not read from the map
        bytes += c.value().size();
      }
      MOCAPDB_RETURN_IF_ERROR(c.status());
      p.at_end = !ok;
    }
    for (const auto& [k, v] : todo) MOCAPDB_RETURN_IF_ERROR(w.put(sealing, k, v));
    p.sealed = todo.size();
    return Status::OK();
  };

  const std::uint64_t batch = std::max<std::uint64_t>(1, options.batch_bytes);
  for (const auto& entry : t().all()) {
    const std::string_view name = entry.first;  // not a structured binding: lambdas below use it (clang 14)
    const storage::Table table = entry.second;
    if (table.seal() == storage::SealMode::kNone) continue;  // the sets
    // Raw u64 values, which older builds read only at 8 bytes: sealed in the
    // last transaction, with the format (FlatBuffer records sealed before
    // it still read in those builds: the verifier ignores trailing bytes).
    if (name == table::kChecksums) continue;
    std::string after;
    bool started = false;
    for (bool done = false; !done;) {
      Pass p;
      Status s = env_->write(
          [&](storage::WriteTxn& w) { return run_pass(w, table, name, started ? &after : nullptr, batch, p); });
      if (!s.ok()) return s.WithContext("upgrade " + std::string(name));
      ++rep.transactions;
      rep.records_sealed += p.sealed;
      rep.records_checked += p.checked;
      if (p.checked > 0) after = p.last;
      started = true;
      done = p.at_end;
    }
  }
  // The last transaction holds the writer's lock: it seals `checksums`, and
  // when anything was written since the batches began (every write bumps
  // meta/state's generation, in older builds too) it rescans for values
  // written unsealed meanwhile; then it marks the file.
  std::uint64_t late = 0, seen = 0, marked_in = 0;
  MOCAPDB_RETURN_IF_ERROR(env_->write([&](storage::WriteTxn& w) -> Status {
    late = seen = 0;
    marked_in = w.snapshot_id();  // this transaction's id: later snapshots see format 3
    auto f = read_format(w);
    if (!f.ok()) return f.status();
    if (*f >= kFormatSealed) return Status::OK();
    auto st = w.get(t().meta, kMetaState);
    if (!st.ok()) return st.status().WithContext("meta/state");
    auto state = decode_state(*st);
    if (!state.ok()) return state.status();
    const bool written_meanwhile = state->generation != generation;
    for (const auto& entry : t().all()) {
      if (entry.second.seal() == storage::SealMode::kNone) continue;
      if (!written_meanwhile && entry.first != table::kChecksums) continue;
      Pass p;
      MOCAPDB_RETURN_IF_ERROR(run_pass(w, entry.second, entry.first, nullptr, UINT64_MAX, p));
      late += p.sealed;
      if (entry.first == table::kChecksums) seen += p.checked;
    }
    return w.put(t().meta.with_seal(storage::SealMode::kRequire), kMetaFormat, encode_format(kFormatSealed));
  }));
  ++rep.transactions;
  rep.records_sealed += late;
  rep.records_checked += seen;
  rep.format_after = kFormatSealed;
  sealed_from(marked_in);  // this handle's next writes seal; snapshots from the mark on are checked
  return finish();
}

}  // namespace mocapdb::db
