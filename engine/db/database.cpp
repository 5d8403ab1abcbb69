// Database::open, the write path (state record, insert, remove, tags), clip
// reads and the model / search-state caches.
#include <algorithm>
#include <ctime>
#include <thread>

#include "engine/db/database_impl.h"
#include "engine/db/format.h"
#include "engine/distance/distance.h"
#include "engine/io/bvh_writer.h"
#include "storage/keys.h"

namespace mocapdb {

Result<std::unique_ptr<Database>> Database::open(const std::filesystem::path& file, const Options& options) {
  return db::DatabaseImpl::open_impl(file, options);
}

namespace db {
using storage::encode_u64;

Result<std::unique_ptr<Database>> DatabaseImpl::open_impl(const std::filesystem::path& file, const Options& options) {
  storage::EnvOptions eo;
  eo.read_only = options.read_only;
  eo.create_if_missing = options.create_if_missing && !options.read_only;
  eo.initial_map_size = options.initial_map_size;
  eo.max_map_size = options.max_map_size;
  eo.no_sync = options.no_sync;
  auto env = storage::Environment::open(file, eo);
  if (!env.ok()) return env.status();
  std::unique_ptr<DatabaseImpl> db(new DatabaseImpl());
  db->env_ = std::move(env).value();
  db->options_ = options;
  MOCAPDB_RETURN_IF_ERROR(db->init_or_check(options.read_only));
  return std::unique_ptr<Database>(std::move(db));
}

Status DatabaseImpl::init_or_check(bool read_only) {
  for (int pass = 0;; ++pass) {
    auto tables = Tables::open(*env_);
    if (!tables.ok()) {
      if (tables.status().IsNotFound()) {
        // Missing tables in a damaged catalog page are damage, not another kind of file.
        if (auto txn = env_->begin_read(); txn.ok()) {
          storage::PageCheck pages;
          if (txn->check_pages("", false, pages).ok() && !pages.problems.empty())
            return Status::Corruption(env_->path().string() + ": " + pages.problems.front());
        }
        if (read_only) return Status::NotSupported(env_->path().string() + ": not a mocapdb database (tables missing)");
      }
      return tables.status();
    }
    t_accept_ = t_require_ = *tables;
    t_accept_.set_seals(storage::SealMode::kAccept);
    t_require_.set_seals(storage::SealMode::kRequire);
    auto txn = env_->begin_read();
    if (!txn.ok()) return txn.status();
    auto f = txn->get(t_accept_.meta, kMetaFormat);
    if (f.ok()) {
      auto v = decode_format(*f);
      if (!v.ok()) return v.status();
      if (*v < kFormatOldest || *v > kFormatVersion)
        return Status::NotSupported("database format " + std::to_string(*v) + ", this build reads formats " +
                                    std::to_string(kFormatOldest) + ".." + std::to_string(kFormatVersion));
      // The mode follows the format read here (not Tables::open's own read:
      // another process may have initialised the file in between).
      if (*v >= kFormatSealed) sealed_from(txn->snapshot_id());
      auto st = txn->get(t().meta, kMetaState);
      if (!st.ok()) return st.status().IsNotFound() ? Status::Corruption("meta/state missing") : st.status();
      return decode_state(*st).status();
    }
    if (!f.status().IsNotFound()) return f.status();
    txn->end();
    if (read_only) return Status::NotSupported(env_->path().string() + ": not initialised as a mocapdb database");
    if (pass > 0) return Status::Corruption("meta/format missing after initialising the file");
    MOCAPDB_RETURN_IF_ERROR(env_->write([&](storage::WriteTxn& w) -> Status {
      if (w.get(t_accept_.meta, kMetaFormat).ok()) return Status::OK();  // another process initialised it
      // A file with records but no format record is damaged, not new:
      // initialising it would reset its state (and reuse clip ids).
      bool holds_records = !w.get(t_accept_.meta, kMetaState).status().IsNotFound();  // damaged counts too
      for (const auto& [name, table] : t_accept_.all()) {
        auto c = w.cursor(table);
        if (c.first() || !c.status().ok()) holds_records = true;  // unreadable counts as holding records
      }
      if (holds_records)
        return Status::Corruption(env_->path().string() + ": meta/format missing in a database that holds records");
      const Tables& created = t_require_;  // a new file is format 3: sealed from its first record
      MOCAPDB_RETURN_IF_ERROR(w.put(created.meta, kMetaFormat, encode_format(kFormatCreate)));
      MOCAPDB_RETURN_IF_ERROR(w.put(created.meta, kMetaState, encode_state(StateRec{})));
      return w.put(created.meta, kMetaParams, encode_params(ParamsRec{}));
    }));
  }  // the second pass opens the file as it now is (its format, or another process's)
}

Status DatabaseImpl::follow_format(const storage::ReadTxn& txn) {
  if (sealed_since_.load(std::memory_order_acquire) != kNotSealed) return Status::OK();  // never goes back
  auto f = txn.get(t_accept_.meta, kMetaFormat);
  if (!f.ok()) return f.status().WithContext("meta/format");
  auto v = decode_format(*f);
  if (!v.ok()) return v.status();
  // A write transaction's id is the snapshot it reads + 1: that snapshot
  // already shows format 3.
  if (*v >= kFormatSealed) sealed_from(txn.snapshot_id() - 1);
  return Status::OK();
}

void DatabaseImpl::sealed_from(std::uint64_t txn_id) const {
  std::uint64_t seen = sealed_since_.load(std::memory_order_acquire);
  while (txn_id < seen && !sealed_since_.compare_exchange_weak(seen, txn_id, std::memory_order_acq_rel)) {
  }
}

int DatabaseImpl::threads() const {
  if (options_.threads > 0) return options_.threads;
  return static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

namespace {
// The handles whose write this thread is inside (A -> B -> A included): a
// write called from a write's callback (import or remove inside write())
// would lock write_mu_ twice on one thread.
thread_local std::vector<const DatabaseImpl*> tl_writing_dbs;
}  // namespace

Status DatabaseImpl::write_with_state(const std::function<Status(storage::WriteTxn&, StateRec&)>& fn) {
  if (options_.read_only) return Status::FailedPrecondition("database opened read-only");
  if (std::find(tl_writing_dbs.begin(), tl_writing_dbs.end(), this) != tl_writing_dbs.end())
    return Status::FailedPrecondition("a write (import, remove, build, write) called inside write()'s callback: "
                                      "use the WriteBatch it was given");
  std::lock_guard<std::mutex> lock(write_mu_);
  struct Writing {
    explicit Writing(const DatabaseImpl* db) { tl_writing_dbs.push_back(db); }
    ~Writing() { tl_writing_dbs.pop_back(); }
  } writing(this);
  return env_->write([&](storage::WriteTxn& txn) -> Status {
    // Another handle or process may have upgraded the file since we looked:
    // its puts must then seal (the writer's lock is held from here).
    MOCAPDB_RETURN_IF_ERROR(follow_format(txn));
    auto bytes = txn.get(t().meta, kMetaState);
    if (!bytes.ok()) return bytes.status().WithContext("meta/state");
    auto state = decode_state(*bytes);
    if (!state.ok()) return state.status();
    StateRec s = *state;
    MOCAPDB_RETURN_IF_ERROR(fn(txn, s));
    s.generation = state->generation + 1;
    return txn.put(t().meta, kMetaState, encode_state(s));
  });
}

Result<std::shared_ptr<const EmbeddingModel>> DatabaseImpl::model(const storage::ReadTxn& txn,
                                                                   std::uint32_t version) const {
  {
    std::lock_guard<std::mutex> lock(cache_mu_);
    if (model_cache_ && model_cache_->version() == version) return model_cache_;
  }
  auto bytes = txn.get(t(txn).models, storage::encode_u32(version));
  if (!bytes.ok())
    return bytes.status().IsNotFound() ? Status::Corruption("models/" + std::to_string(version) + ": missing")
                                       : bytes.status();
  auto m = EmbeddingModel::decode(*bytes, "models/" + std::to_string(version), threads());
  if (!m.ok()) return m.status();
  std::lock_guard<std::mutex> lock(cache_mu_);
  model_cache_ = *m;
  return *m;
}

Result<std::shared_ptr<const SearchState>> DatabaseImpl::search_state(const storage::ReadTxn& txn) const {
  auto bytes = txn.get(t(txn).meta, kMetaState);
  if (!bytes.ok()) return bytes.status().WithContext("meta/state");
  auto state = decode_state(*bytes);
  if (!state.ok()) return state.status();
  std::shared_ptr<const SearchState> cached;
  {
    std::lock_guard<std::mutex> lock(cache_mu_);
    if (search_cache_ && search_cache_->state.generation == state->generation) return search_cache_;
    cached = search_cache_;
  }
  // Another generation of the same model and index: derive it from the
  // cached one (what an insert/remove/tag changes), not from scratch.
  if (cached) {
    auto workers = query_workers(threads());
    auto s = refresh_search_state(txn, t(txn), *cached, *state, &workers->workers);
    if (s.ok()) {
      std::lock_guard<std::mutex> lock(cache_mu_);
      if (!search_cache_ || search_cache_->state.generation <= state->generation) search_cache_ = *s;
      return *s;
    }
    // Otherwise (changed model/index/parameters, or an error) the full load
    // decides, and reports any damage with its own context.
  }
  std::shared_ptr<const EmbeddingModel> m;
  if (state->model_version != 0) {
    auto got = model(txn, state->model_version);
    if (!got.ok()) return got.status();
    m = *got;
  }
  auto workers = query_workers(threads());
  auto s = load_search_state(txn, t(txn), *state, m, &workers->workers);
  if (!s.ok()) return s.status();
  std::lock_guard<std::mutex> lock(cache_mu_);
  if (!search_cache_ || search_cache_->state.generation <= state->generation) search_cache_ = *s;
  return *s;
}

namespace {

std::string tag_key(const std::string& k, const std::string& v) { return k + "=" + v; }

}  // namespace

Status DatabaseImpl::insert_prepared(storage::WriteTxn& txn, StateRec& state, const PreparedClip& p, ClipId* out) {
  std::string sum = encode_u64(p.info.checksum);
  if (auto dup = txn.get(t().checksums, sum); dup.ok()) {
    auto other = storage::decode_u64(*dup);
    return Status::AlreadyExists(p.path.string() + ": already imported as clip " +
                                 (other.ok() ? std::to_string(*other) : std::string("?")));
  } else if (!dup.status().IsNotFound()) {
    return dup.status();
  }
  ClipInfo info = p.info;
  if (p.keep_id != 0) {
    info.id = p.keep_id;
    state.next_clip_id = std::max(state.next_clip_id, p.keep_id + 1);
    info.imported_unix = p.keep_imported_unix;
  } else {
    info.id = state.next_clip_id++;
    info.imported_unix = static_cast<std::int64_t>(std::time(nullptr));
  }
  std::string key = encode_u64(info.id);
  // Features and embedding first (nothing written yet when they fail): a
  // model trained since the clip was prepared (another thread's build, at
  // another frame rate) gets features recomputed at its rate, as build does.
  std::shared_ptr<const EmbeddingModel> mdl;
  const FramesRec* features = &p.features;
  FramesRec recomputed;
  Embedded e;
  if (state.model_version != 0) {
    auto m = model(txn, state.model_version);
    if (!m.ok()) return m.status();
    mdl = *m;
    if (p.embedded && p.embedded_with == state.model_version) {
      e = *p.embedded;
    } else {
      if (p.features.fps != mdl->spec().features.fps) {
        features::FeatureOptions fo;  // as build recomputes a stored clip's (the model's weights act later)
        fo.fps = mdl->spec().features.fps;
        auto f = features_from_motion(info, p.motion, fo, p.features.fps);
        if (!f.ok()) return f.status().WithContext(p.path.string());
        recomputed = std::move(f).value();
        features = &recomputed;
      }
      auto got = mdl->embed(features->values.data(), features->frames);
      if (!got.ok()) return got.status().WithContext(p.path.string());
      e = std::move(got).value();
    }
  }
  MOCAPDB_RETURN_IF_ERROR(txn.put(t().clips, key, encode_clip(info, p.format), storage::PutFlags::kNoOverwrite));
  MOCAPDB_RETURN_IF_ERROR(txn.put(t().checksums, sum, key));
  MOCAPDB_RETURN_IF_ERROR(txn.put(t().motion, key, encode_motion(p.motion)));
  MOCAPDB_RETURN_IF_ERROR(txn.put(t().features, key, encode_features(*features)));
  for (const auto& [k, v] : info.tags) MOCAPDB_RETURN_IF_ERROR(txn.put(t().tags, tag_key(k, v), key));
  if (state.model_version != 0) {
    FramesRec rec;
    rec.frames = e.frames;
    rec.dims = e.dims;
    rec.model_version = state.model_version;
    rec.residual_mean = e.residual_mean;
    rec.residual_max = e.residual_max;
    rec.trim_begin = e.trim_begin;
    rec.values = e.values;
    MOCAPDB_RETURN_IF_ERROR(txn.put(t().embeddings, key, encode_embedding(rec)));
    if (state.index_version != 0) {
      IndexState idx;
      Status header = load_index_header(txn, t(), idx);
      if (header.IsNotFound())  // the state names an index: damage, which build mends
        return Status::Corruption("index v" + std::to_string(state.index_version) + ": " + header.message() +
                                  " (run build)");
      MOCAPDB_RETURN_IF_ERROR(header);
      if (idx.model_version == state.model_version) {
        distance::Workspace ws;
        distance::SeqView view{rec.values.data(), rec.frames, rec.dims};
        std::vector<float> dists(idx.refs.size());
        for (std::size_t j = 0; j < idx.refs.size(); ++j)
          dists[j] = static_cast<float>(distance::compute(view, idx.refs[j].view(), idx.dparams, distance::kInfinity, ws));
        auto row = index::make_row(idx.dri, info.id, std::move(dists));
        if (!row.ok()) return row.status();
        MOCAPDB_RETURN_IF_ERROR(index_insert_row(txn, t(), idx, *row));
        ++state.clips_since_index;
      }
    }
  }
  ++state.clip_count;
  if (out) *out = info.id;
  return Status::OK();
}

Status DatabaseImpl::remove_references_to(storage::WriteTxn& txn, const std::string& key) {
  std::vector<std::pair<std::string, std::string>> tag_entries;  // (tag key, id key)
  std::vector<std::string> checksums;
  {
    auto c = txn.cursor(t().tags);
    for (bool ok = c.first(); ok; ok = c.next())
      if (c.value() == key) tag_entries.emplace_back(c.key(), c.value());
    MOCAPDB_RETURN_IF_ERROR(c.status());
  }
  {
    auto c = txn.cursor(t().checksums);
    for (bool ok = c.first(); ok; ok = c.next())
      if (c.value_status().ok() && c.value() == key) checksums.emplace_back(c.key());
    MOCAPDB_RETURN_IF_ERROR(c.status());
  }
  for (const auto& [tag, id] : tag_entries) MOCAPDB_RETURN_IF_ERROR(txn.del_dup(t().tags, tag, id));
  for (const auto& sum : checksums) MOCAPDB_RETURN_IF_ERROR(txn.del(t().checksums, sum));
  return Status::OK();
}

Status DatabaseImpl::remove_in(storage::WriteTxn& txn, StateRec& state, ClipId id) {
  std::string key = encode_u64(id);
  auto bytes = txn.get(t().clips, key);
  if (bytes.status().IsNotFound()) return Status::NotFound("clip " + std::to_string(id));
  // A record failing its seal or its decoding is Corruption either way.
  auto info = bytes.ok() ? decode_clip(*bytes, "clips/" + std::to_string(id)) : Result<ClipInfo>(bytes.status());
  if (info.ok()) {
    for (const auto& [k, v] : info->tags) {
      Status s = txn.del_dup(t().tags, tag_key(k, v), key);
      if (!s.ok() && !s.IsNotFound()) return s;
    }
    Status s = txn.del(t().checksums, encode_u64(info->checksum));
    if (!s.ok() && !s.IsNotFound()) return s;
  } else if (info.status().IsCorruption()) {
    // A damaged clip record cannot name its tags and checksum: the entries
    // pointing at this id are found by scanning those tables, so that rm
    // mends the file instead of refusing (salvage is the other way). The
    // keyed records go first: a damaged page of the clips table fails here
    // before anything is written.
    Status d = txn.del(t().clips, key);
    if (!d.ok() && !d.IsNotFound()) return d;
    MOCAPDB_RETURN_IF_ERROR(remove_references_to(txn, key));
  } else {
    return info.status();
  }
  for (auto table : {t().clips, t().motion, t().features, t().embeddings}) {
    Status d = txn.del(table, key);
    if (!d.ok() && !d.IsNotFound()) return d;
  }
  if (state.index_version != 0) {
    IndexState idx;
    Status h = load_index_header(txn, t(), idx);
    if (h.ok()) {
      MOCAPDB_RETURN_IF_ERROR(index_remove_row(txn, t(), idx, id));
    } else if (!h.IsNotFound()) {
      return h;
    }
  }
  if (state.clip_count > 0) --state.clip_count;
  return Status::OK();
}

Status DatabaseImpl::set_tag_in(storage::WriteTxn& txn, ClipId id, const std::string& key, const std::string& value) {
  if (Status tag = check_tag(key, value); !tag.ok() && !value.empty()) return tag;
  std::string k = encode_u64(id);
  auto bytes = txn.get(t().clips, k);
  if (!bytes.ok()) return bytes.status().IsNotFound() ? Status::NotFound("clip " + std::to_string(id)) : bytes.status();
  auto info = decode_clip(*bytes, "clips/" + std::to_string(id));
  if (!info.ok()) return info.status();
  auto it = info->tags.find(key);
  if (it != info->tags.end()) {
    Status s = txn.del_dup(t().tags, tag_key(key, it->second), k);
    if (!s.ok() && !s.IsNotFound()) return s;
    info->tags.erase(it);
  }
  if (!value.empty()) {
    info->tags[key] = value;
    MOCAPDB_RETURN_IF_ERROR(txn.put(t().tags, tag_key(key, value), k));
  }
  auto motion = txn.get(t().motion, k);
  std::uint8_t format = 0;
  if (motion.ok()) {
    auto m = decode_motion(*motion, "motion/" + std::to_string(id));
    if (m.ok()) format = static_cast<std::uint8_t>(m->format);
  }
  return txn.put(t().clips, k, encode_clip(*info, info->format == "asf/amc" ? 1 : format));
}

namespace {

class WriteBatchImpl final : public WriteBatch {
 public:
  WriteBatchImpl(DatabaseImpl& db, storage::WriteTxn& txn, StateRec& state) : db_(db), txn_(txn), state_(state) {}
  Result<ClipId> insert_file(const std::filesystem::path& file, const ImportOptions& options) override {
    auto ctx = context(options);
    if (!ctx.ok()) return ctx.status();
    return insert(prepare_clip(file, *ctx));
  }
  Result<ClipId> insert_bvh_text(std::string_view text, const std::string& name, const ImportOptions& options) override {
    auto ctx = context(options);
    if (!ctx.ok()) return ctx.status();
    return insert(prepare_bvh_text(text, name, *ctx));
  }
  Status remove(ClipId id) override { return db_.remove_in(txn_, state_, id); }
  Status set_tag(ClipId id, const std::string& key, const std::string& value) override {
    return db_.set_tag_in(txn_, id, key, value);
  }

 private:
  Result<PrepareContext> context(const ImportOptions& options) {
    std::shared_ptr<const EmbeddingModel> m;
    if (state_.model_version) {
      auto got = db_.model(txn_, state_.model_version);
      if (!got.ok()) return got.status();
      m = *got;
    }
    return make_prepare_context(options, m ? m->spec().features.fps : features::FeatureOptions{}.fps, m);
  }
  Result<ClipId> insert(Result<PreparedClip> p) {
    if (!p.ok()) return p.status();
    ClipId id = 0;
    MOCAPDB_RETURN_IF_ERROR(db_.insert_prepared(txn_, state_, *p, &id));
    return id;
  }

  DatabaseImpl& db_;
  storage::WriteTxn& txn_;
  StateRec& state_;
};

}  // namespace

Status DatabaseImpl::write(const std::function<Status(WriteBatch& batch)>& fn) {
  return write_with_state([&](storage::WriteTxn& txn, StateRec& state) {
    WriteBatchImpl batch(*this, txn, state);
    return fn(batch);
  });
}

Status DatabaseImpl::remove(ClipId id) {
  return write_with_state([&](storage::WriteTxn& txn, StateRec& state) { return remove_in(txn, state, id); });
}

namespace {

// A clip record read as it is stored, its embedding's fields from the
// embedding record's header when that is of the current model (else left
// unset): what listing gives when the search state cannot load (a damaged
// embedding or index record), so the clips stay visible.
Status read_clip_record(const storage::ReadTxn& txn, const Tables& t, std::uint32_t model_version, ClipId id,
                        std::string_view bytes, ClipInfo& out) {
  auto info = decode_clip(bytes, "clips/" + std::to_string(id));
  if (!info.ok()) return info.status();
  out = std::move(info).value();
  if (model_version == 0) return Status::OK();
  auto e = txn.get(t.embeddings, encode_u64(id));
  if (!e.ok()) {
    if (!e.status().IsNotFound()) out.embedding_problem = e.status().WithContext("embeddings/" + std::to_string(id)).ToString();
    return Status::OK();
  }
  auto head = peek_embedding(*e, "embeddings/" + std::to_string(id));
  if (!head.ok()) {
    out.embedding_problem = head.status().ToString();
    return Status::OK();
  }
  if (head->model_version != model_version) return Status::OK();
  out.model_version = head->model_version;
  out.embedded_frames = head->frames;
  out.residual_mean = head->residual_mean;
  out.trim_begin = head->trim_begin;
  return Status::OK();
}

Result<std::uint32_t> current_model_version(const storage::ReadTxn& txn, const Tables& t) {
  auto bytes = txn.get(t.meta, kMetaState);
  if (!bytes.ok()) return bytes.status().WithContext("meta/state");
  auto state = decode_state(*bytes);
  if (!state.ok()) return state.status();
  return state->model_version;
}

}  // namespace

Result<ClipInfo> DatabaseImpl::clip(ClipId id) const {
  auto txn = env_->begin_read();
  if (!txn.ok()) return txn.status();
  auto s = search_state(*txn);
  if (!s.ok()) {
    if (!s.status().IsCorruption()) return s.status();
    // Read the one record instead (the state's damage may lie elsewhere).
    auto version = current_model_version(*txn, t(*txn));
    if (!version.ok()) return s.status();
    auto bytes = txn->get(t(*txn).clips, encode_u64(id));
    if (!bytes.ok()) return bytes.status().IsNotFound() ? Status::NotFound("clip " + std::to_string(id)) : bytes.status();
    ClipInfo info;
    MOCAPDB_RETURN_IF_ERROR(read_clip_record(*txn, t(*txn), *version, id, *bytes, info));
    return info;
  }
  auto it = (*s)->clips.find(id);
  if (it == (*s)->clips.end()) return Status::NotFound("clip " + std::to_string(id));
  return it->second;
}

Result<std::vector<ClipInfo>> DatabaseImpl::clips(const std::map<std::string, std::string>& filter,
                                                  std::vector<ClipId>* damaged) const {
  auto txn = env_->begin_read();
  if (!txn.ok()) return txn.status();
  return clips_in(*txn, filter, damaged);
}

Result<std::vector<ClipInfo>> DatabaseImpl::clips_in(const storage::ReadTxn& txn,
                                                     const std::map<std::string, std::string>& filter,
                                                     std::vector<ClipId>* damaged) const {
  auto s = search_state(txn);
  std::map<ClipId, ClipInfo> read;  // when the state cannot load: the clip records as stored
  if (!s.ok()) {
    if (!s.status().IsCorruption()) return s.status();
    auto version = current_model_version(txn, t(txn));
    if (!version.ok()) return s.status();
    auto c = txn.cursor(t(txn).clips);
    for (bool more = c.first(); more; more = c.next()) {
      auto id = storage::decode_u64(c.key());
      if (!id.ok()) return s.status();  // the clip table itself: nothing to list by
      Status record = c.value_status();
      if (record.ok()) record = read_clip_record(txn, t(txn), *version, *id, c.value(), read[*id]);
      if (!record.ok() && damaged && record.IsCorruption()) {
        read.erase(*id);
        damaged->push_back(*id);
        continue;
      }
      if (!record.ok()) return c.value_status().ok() ? record : s.status();
    }
    if (!c.status().ok()) return c.status();
  }
  std::vector<ClipInfo> out;
  const auto take = [&](const auto& all) {
    for (const auto& [id, info] : all) {
      bool keep = true;
      for (const auto& [k, v] : filter) {
        auto it = info.tags.find(k);
        if (it == info.tags.end() || it->second != v) keep = false;
      }
      if (keep) out.push_back(info);
    }
  };
  if (s.ok())
    take((*s)->clips);
  else
    take(read);
  std::sort(out.begin(), out.end(), [](const ClipInfo& a, const ClipInfo& b) { return a.id < b.id; });
  return out;
}

Result<std::string> DatabaseImpl::export_bvh(ClipId id) const {
  auto txn = env_->begin_read();
  if (!txn.ok()) return txn.status();
  auto bytes = txn->get(t(*txn).motion, encode_u64(id));
  if (!bytes.ok()) return bytes.status().IsNotFound() ? Status::NotFound("clip " + std::to_string(id)) : bytes.status();
  auto m = decode_motion(*bytes, "motion/" + std::to_string(id));
  if (!m.ok()) return m.status();
  return io::write_bvh(*m);
}

}  // namespace db

std::string_view canonical_joint_name(std::size_t i) {
  static_assert(kCanonicalJoints == static_cast<std::size_t>(skeleton::kCanonicalJointCount));
  return i < kCanonicalJoints ? skeleton::canonical_name(skeleton::joint_at(static_cast<int>(i))) : std::string_view();
}

namespace db {

Result<std::vector<std::string>> DatabaseImpl::mapped_joints(ClipId id) const {
  auto txn = env_->begin_read();
  if (!txn.ok()) return txn.status();
  const std::string key = encode_u64(id), context = "clips/" + std::to_string(id);
  auto cb = txn->get(t(*txn).clips, key);
  if (!cb.ok()) return cb.status().IsNotFound() ? Status::NotFound("clip " + std::to_string(id)) : cb.status();
  auto info = decode_clip(*cb, context);
  if (!info.ok()) return info.status();
  if (info->joint_map.empty()) return std::vector<std::string>();
  auto mb = txn->get(t(*txn).motion, key);
  if (mb.status().IsNotFound()) return Status::Corruption("motion/" + std::to_string(id) + ": missing (its clip record is there)");
  if (!mb.ok()) return mb.status();  // names the table and key itself
  auto m = decode_motion(*mb, "motion/" + std::to_string(id));
  if (!m.ok()) return m.status();
  auto mapping = stored_joint_mapping(*info, *m, context);
  if (!mapping.ok()) return mapping.status();
  std::vector<std::string> names;
  for (std::int32_t j : (*mapping)->joint_index) names.push_back(m->joints[static_cast<std::size_t>(j)].name);
  return names;
}

}  // namespace db
}  // namespace mocapdb
