// verify: decode every record and check the cross-table invariants.
#include <algorithm>
#include <cmath>
#include <optional>
#include <set>
#include <unordered_map>
#include <unordered_set>

#include "engine/db/database_impl.h"
#include "engine/db/format.h"
#include "storage/keys.h"

namespace mocapdb::db {
namespace {

struct Checker {
  VerifyReport& report;
  std::set<std::string, std::less<>> visited;  // tables each() went through
  std::unordered_set<std::string> seal_reported;  // messages of read failures already reported
  void problem(const std::string& what) {
    if (report.problems.size() < 10000) report.problems.push_back(what);
  }
  void status(const Status& s) {
    if (!s.ok()) problem(s.ToString());
  }
};

// Visits every entry of a table; `fn(key, value)` returns a Status that is
// recorded as a problem when not OK. `damaged(key)`, when given, hears of
// each record that fails its seal (reported here, not passed to fn).
template <typename Fn>
void each(const storage::ReadTxn& txn, storage::Table table, std::string_view name, Checker& ck, Fn fn,
          const std::function<void(std::string_view)>& damaged = {}) {
  ck.visited.emplace(name);
  auto c = txn.cursor(table);
  for (bool ok = c.first(); ok; ok = c.next()) {
    ++ck.report.records_checked;
    if (!c.value_status().ok()) {  // a record failing its seal is not decoded
      ck.status(c.value_status());
      ck.seal_reported.insert(c.value_status().message());
      if (damaged) damaged(c.key());
      continue;
    }
    if (table.seal() != storage::SealMode::kNone && !c.value_sealed()) ++ck.report.unsealed_records;
    ck.status(fn(c.key(), c.value()));
  }
  if (!c.status().ok()) ck.problem(std::string(name) + ": " + c.status().ToString());
}

std::string k64(std::string_view name, std::string_view key) {
  return std::string(name) + "/" + (key.size() == 8 ? std::to_string(storage::load_u64_be(key)) : std::string("?"));
}

// A row's stored reference distances are plain floats (no blob checksum):
// recompute them from the clip's embedding and the reference sequences, so
// a damaged row -- which would prune true hits silently -- is reported.
// Cost: M distance computations per clip (what an insert pays).
Status check_ref_distances(const storage::ReadTxn& txn, const Tables& t, const IndexState& idx, ClipId id,
                           const index::ClipRow& row, const std::string& context, distance::Workspace& ws) {
  if (row.ref_dist.size() != idx.refs.size()) return Status::OK();  // decode_refrow reports the width
  auto bytes = txn.get(t.embeddings, storage::encode_u64(id));
  if (!bytes.ok()) return Status::OK();  // the embeddings check reports it
  auto e = decode_embedding(*bytes, "embeddings/" + std::to_string(id));
  if (!e.ok()) return Status::OK();
  distance::SeqView view{e->values.data(), e->frames, e->dims};
  for (std::size_t j = 0; j < idx.refs.size(); ++j) {
    const double want = distance::compute(view, idx.refs[j].view(), idx.dparams, distance::kInfinity, ws);
    const double got = row.ref_dist[j];
    // Stored as float(want): allow float rounding only.
    if (!(std::abs(got - want) <= 1e-6 * std::max(1.0, std::abs(want))))
      return Status::Corruption(context + ": distance to reference " + std::to_string(j) + " is " +
                                std::to_string(got) + ", recomputed " + std::to_string(want));
  }
  return Status::OK();
}

}  // namespace

Result<VerifyReport> DatabaseImpl::verify() const {
  return out_of_memory_is_status("verify", [&] { return verify_all(); });
}

Result<VerifyReport> DatabaseImpl::verify_all() const {
  VerifyReport report;
  Checker ck{report, {}, {}};
  auto txn = env_->begin_read();
  if (!txn.ok()) return txn.status();
  // A handle that has not written since another process upgraded the file
  // learns it here: the snapshot's own format decides the set.
  if (auto f = txn->get(t_accept_.meta, kMetaFormat); f.ok())
    if (auto v = decode_format(*f); v.ok() && *v >= kFormatSealed) sealed_from(txn->snapshot_id());
  const Tables& tt = t(*txn);  // the set this snapshot's format calls for, for the whole check
  // The B-tree pages first (every table's, overflow headers too): a record
  // check over a damaged page would report every clip under it, or stop
  // LMDB, which trusts its pages.
  storage::PageCheck pages;
  MOCAPDB_RETURN_IF_ERROR(txn->check_pages("", true, pages));
  for (const auto& h : pages.write_hazards) ck.problem(h);  // damage a write would act on; records still readable
  if (!pages.problems.empty() && pages.ownership_only) {
    // Pages of two owners through the free list, or of none: the trees
    // hold, so the records are checked too (a write would act on it: writes refuse).
    for (const auto& p : pages.problems) ck.problem(p);
  } else if (!pages.problems.empty()) {
    for (const auto& p : pages.problems) ck.problem(p);
    ck.problem("records not checked: the pages above are damaged (`mocapdb salvage DB COPY` copies the intact clips)");
    return report;
  }
  auto sb = txn->get(tt.meta, kMetaState);
  if (!sb.ok()) return sb.status().WithContext("meta/state");
  auto state = decode_state(*sb);
  if (!state.ok()) return state.status();
  for (auto key : {kMetaFormat, kMetaParams}) {
    auto v = txn->get(tt.meta, key);
    ++report.records_checked;
    if (!v.ok()) {
      ck.problem("meta/" + std::string(key) + ": " + v.status().ToString());
      ck.seal_reported.insert(v.status().message());
    }
    else if (key == kMetaParams) ck.status(decode_params(*v).status());
    else if (auto f = decode_format(*v); f.ok()) report.format = *f;
    else ck.status(f.status());
  }


  std::unordered_map<ClipId, ClipInfo> clips;
  ClipId max_id = 0;
  each(*txn, tt.clips, table::kClips, ck, [&](std::string_view k, std::string_view v) -> Status {
    auto id = storage::decode_u64(k);
    if (!id.ok()) return Status::Corruption("clips: key is not a clip id");
    auto c = decode_clip(v, k64(table::kClips, k));
    if (!c.ok()) return c.status();
    if (c->id != *id) return Status::Corruption(k64(table::kClips, k) + ": record names clip " + std::to_string(c->id));
    max_id = std::max(max_id, *id);
    clips.emplace(*id, std::move(c).value());
    return Status::OK();
  });
  if (clips.size() != state->clip_count)
    ck.problem("meta/state: clip_count " + std::to_string(state->clip_count) + " but " + std::to_string(clips.size()) +
               " clip records");
  if (state->next_clip_id <= max_id) ck.problem("meta/state: next_clip_id would reuse clip " + std::to_string(max_id));

  // Per-clip tables: decodable, no orphans, none missing.
  auto per_clip = [&](storage::Table table, std::string_view name, bool required,
                      const std::function<Status(ClipId, std::string_view)>& decode) {
    std::unordered_set<ClipId> seen;  // a damaged record is reported as damaged, not also as missing
    each(
        *txn, table, name, ck,
        [&](std::string_view k, std::string_view v) -> Status {
          auto id = storage::decode_u64(k);
          if (!id.ok()) return Status::Corruption(std::string(name) + ": key is not a clip id");
          seen.insert(*id);
          if (!clips.count(*id)) return Status::Corruption(k64(name, k) + ": no such clip (orphan)");
          return decode(*id, v);
        },
        [&](std::string_view k) {
          if (auto id = storage::decode_u64(k); id.ok()) seen.insert(*id);
        });
    if (required)
      for (const auto& [id, c] : clips)
        if (!seen.count(id)) ck.problem(std::string(name) + "/" + std::to_string(id) + ": missing");
  };
  per_clip(tt.motion, table::kMotion, true, [&](ClipId id, std::string_view v) {
    auto m = decode_motion(v, "motion/" + std::to_string(id));
    if (!m.ok()) return m.status();
    return check_motion_fits_clip(clips[id], *m, id);
  });
  per_clip(tt.features, table::kFeatures, true,
           [&](ClipId id, std::string_view v) { return decode_features(v, "features/" + std::to_string(id)).status(); });
  // The current model's frame width, which every embedding must have (a
  // damaged model record is reported under Models below).
  // Decoded once: an Isomap model carries its training embedding and graph.
  std::uint32_t model_dims = 0;
  const auto model_context = [](std::uint32_t version) { return "models/" + std::to_string(version); };
  std::optional<Status> current_model;  // its decode's status, reused by the models check below
  if (state->model_version) {
    auto mb = txn->get(tt.models, storage::encode_u32(state->model_version));
    if (mb.ok()) {
      auto m = EmbeddingModel::decode(*mb, model_context(state->model_version), 1);
      current_model = m.status();
      if (m.ok()) model_dims = (*m)->dims();
    }
  }
  per_clip(tt.embeddings, table::kEmbeddings, state->model_version != 0, [&](ClipId id, std::string_view v) {
    auto e = decode_embedding(v, "embeddings/" + std::to_string(id));
    if (!e.ok()) return e.status();
    if (model_dims && e->model_version == state->model_version && e->dims != model_dims)
      return Status::Corruption("embeddings/" + std::to_string(id) + ": " + std::to_string(e->dims) +
                                " values per frame, the model gives " + std::to_string(model_dims));
    if (e->model_version != state->model_version)
      return Status::Corruption("embeddings/" + std::to_string(id) + ": model version " +
                                std::to_string(e->model_version) + ", current is " +
                                std::to_string(state->model_version));
    return Status::OK();
  });

  // Checksums and tags both ways.
  std::unordered_map<ClipId, std::uint64_t> checksum_of;
  each(*txn, tt.checksums, table::kChecksums, ck, [&](std::string_view k, std::string_view v) -> Status {
    auto sum = storage::decode_u64(k);
    auto id = storage::decode_u64(v);
    if (!sum.ok() || !id.ok()) return Status::Corruption("checksums: bad entry");
    auto it = clips.find(*id);
    if (it == clips.end()) return Status::Corruption("checksums/" + std::to_string(*sum) + ": names missing clip");
    if (it->second.checksum != *sum) return Status::Corruption("checksums/" + std::to_string(*sum) + ": clip disagrees");
    checksum_of[*id] = *sum;
    return Status::OK();
  });
  std::set<std::pair<std::string, ClipId>> tag_entries;
  each(*txn, tt.tags, table::kTags, ck, [&](std::string_view k, std::string_view v) -> Status {
    auto id = storage::decode_u64(v);
    if (!id.ok()) return Status::Corruption("tags/" + std::string(k) + ": value is not a clip id");
    tag_entries.emplace(std::string(k), *id);
    auto it = clips.find(*id);
    if (it == clips.end()) return Status::Corruption("tags/" + std::string(k) + ": names missing clip " + std::to_string(*id));
    auto eq = k.find('=');
    std::string key(k.substr(0, eq)), value(eq == std::string_view::npos ? "" : k.substr(eq + 1));
    auto t = it->second.tags.find(key);
    if (t == it->second.tags.end() || t->second != value)
      return Status::Corruption("tags/" + std::string(k) + ": clip " + std::to_string(*id) + " lacks the tag");
    return Status::OK();
  });
  for (const auto& [id, c] : clips) {
    if (!checksum_of.count(id)) ck.problem("checksums: clip " + std::to_string(id) + " not indexed by checksum");
    for (const auto& [k, v] : c.tags)
      if (!tag_entries.count({k + "=" + v, id}))
        ck.problem("tags/" + k + "=" + v + ": clip " + std::to_string(id) + " not indexed");
  }

  // Models.
  each(*txn, tt.models, table::kModels, ck, [&](std::string_view k, std::string_view v) -> Status {
    if (k.size() != 4) return Status::Corruption("models: a key of " + std::to_string(k.size()) + " bytes (4 expected)");
    const std::uint32_t version = storage::load_u32_be(k);
    if (state->model_version && version == state->model_version && current_model) return *current_model;
    return EmbeddingModel::decode(v, model_context(version), 1).status();
  });
  if (state->model_version && !txn->get(tt.models, storage::encode_u32(state->model_version)).ok())
    ck.problem("models/" + std::to_string(state->model_version) + ": the current model is missing");

  // Index.
  if (state->index_version) {
    IndexState idx;
    // The rows first: damaged stored sets (checked last) leave the row checks done.
    Status s = load_index_rows(*txn, tt, idx);
    report.records_checked += idx.refs.size() + 1;
    if (!s.ok()) {
      ck.problem("index: " + s.ToString());
      ck.seal_reported.insert(s.message());
    } else {
      if (idx.version != state->index_version) ck.problem("index/current: version disagrees with meta/state");
      std::unordered_set<ClipId> rows;
      for (const auto& row : idx.dri.rows) rows.insert(row.clip);
      distance::Workspace ws;
      each(*txn, tt.refdist, table::kRefDist, ck, [&](std::string_view k, std::string_view v) -> Status {
        auto id = storage::decode_u64(k);
        if (!id.ok() || !clips.count(*id)) return Status::Corruption(k64(table::kRefDist, k) + ": orphan row");
        std::uint32_t version = 0;
        index::ClipRow row;
        MOCAPDB_RETURN_IF_ERROR(decode_refrow(v, idx.refs.size(), k64(table::kRefDist, k), &version, row));
        if (version != idx.version)
          return Status::Corruption(k64(table::kRefDist, k) + ": row of index version " + std::to_string(version));
        if (idx.model_version == state->model_version)
          return check_ref_distances(*txn, tt, idx, *id, row, k64(table::kRefDist, k), ws);
        return Status::OK();
      });
      if (idx.model_version == state->model_version)
        for (const auto& [id, c] : clips)
          if (!rows.count(id)) ck.problem("refdist/" + std::to_string(id) + ": clip missing from the index");
      const Status sets = load_index_sets(*txn, tt, idx);
      if (!sets.ok()) ck.problem("index: " + sets.ToString());
      for (std::size_t j = 0; sets.ok() && j < idx.dri.references.size(); ++j) {
        const auto& ref = idx.dri.references[j];
        std::set<ClipId> far(idx.dri.far[j].begin(), idx.dri.far[j].end());
        std::set<ClipId> near(idx.dri.near[j].begin(), idx.dri.near[j].end());
        report.records_checked += far.size() + near.size();
        for (const auto& row : idx.dri.rows) {
          double d = row.ref_dist[j];
          if (index::in_far(ref, d) != (far.count(row.clip) > 0))
            ck.problem("far/" + std::to_string(j) + ": clip " + std::to_string(row.clip) + " membership disagrees with d=" +
                       std::to_string(d) + ", mu+omega=" + std::to_string(ref.mu + ref.omega));
          if (index::in_near(ref, d) != (near.count(row.clip) > 0))
            ck.problem("near/" + std::to_string(j) + ": clip " + std::to_string(row.clip) + " membership disagrees with d=" +
                       std::to_string(d) + ", mu-omega=" + std::to_string(ref.mu - ref.omega));
          far.erase(row.clip);
          near.erase(row.clip);
        }
        for (ClipId c : far) ck.problem("far/" + std::to_string(j) + ": names clip " + std::to_string(c) + " without a row");
        for (ClipId c : near) ck.problem("near/" + std::to_string(j) + ": names clip " + std::to_string(c) + " without a row");
      }
    }
  }
  // Seals of the tables each() did not go through (read by key above, or
  // not at all: index, refseq, and refdist without a loadable index). A
  // failure already reported by a read above (meta, load_index_full's first
  // error) is not reported twice.
  for (const auto& [name, table] : tt.all()) {
    if (table.seal() == storage::SealMode::kNone || ck.visited.count(name)) continue;
    auto c = txn->cursor(table);
    for (bool ok = c.first(); ok; ok = c.next()) {
      if (!c.value_status().ok()) {
        if (!ck.seal_reported.count(c.value_status().message())) ck.status(c.value_status());
      } else if (!c.value_sealed()) {
        ++report.unsealed_records;
      }
    }
    if (!c.status().ok()) ck.problem(std::string(name) + ": " + c.status().ToString());
  }
  return report;
}

}  // namespace mocapdb::db
