// salvage: a new database file from the intact clips of a damaged one.
//
// The source is read at the storage level (no Database::open: its meta
// records may be the damage), by key only: clip ids are looked up one by
// one, never walked with a cursor, because LMDB (no page checksums) aborts
// the process when a cursor steps onto a page whose header is damaged, while
// a lookup reports it (MDB_CORRUPTED) and costs only the keys under it. The
// copy is a new DatabaseImpl written through insert_prepared, the path every
// import takes, so its tables, tags and checksums are what an import writes.
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <map>
#include <set>
#include <thread>

#include "engine/db/database_impl.h"
#include "engine/db/format.h"
#include "storage/private_file.h"
#include "storage/keys.h"

namespace mocapdb {
namespace {

namespace fs = std::filesystem;
using db::DatabaseImpl;
using db::FramesRec;
using db::PreparedClip;
using db::Tables;

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

std::string id_label(std::string_view table, ClipId id) { return std::string(table) + "/" + std::to_string(id); }

// The source's read transaction, begun again after a failed lookup: LMDB
// marks a transaction that met a damaged page unusable, and the next key
// may lie under intact pages. A view get() returns is valid until the next
// get() (a failure ends the transaction it came from): callers decode or
// copy it first. A file no one writes (salvage's case) gives every
// transaction the same snapshot.
class SourceReader {
 public:
  explicit SourceReader(storage::Environment& env) : env_(env) {}
  // Checks every table's pages once (ReadTxn::check_pages); a table that
  // fails is read around its damage from then on: each lookup's own path
  // is checked first (check_path) and a damaged one is that key's loss.
  // Every table counts as damaged until its check passes. FailedPrecondition
  // when no table's pages could be checked (the file's map not located):
  // nothing would be read, and nothing is read unchecked.
  Status find_damaged_tables(const Tables& src, SalvageReport& report) {
    const auto all = src.all();
    for (const auto& [name, table] : all) damaged_.insert(table.dbi());
    if (!txn_) MOCAPDB_RETURN_IF_ERROR(begin());
    std::size_t skipped = 0;
    for (const auto& [name, table] : all) {
      storage::PageCheck check;
      const Status checked = txn_->check_pages(name, false, check);
      // A check that could not run (an error, the map not located) is no evidence the table holds.
      if (checked.ok() && !check.skipped && check.problems.empty()) {
        damaged_.erase(table.dbi());
        continue;
      }
      skipped += checked.ok() && check.skipped;
      const std::string what = !checked.ok() ? std::string(name) + ": " + checked.ToString()
                               : check.skipped ? std::string(name) + ": its pages could not be checked (the map not located)"
                                               : check.problems.front();
      report.problems.push_back(what + " (the table is read around the damage)");
      if (!checked.ok()) MOCAPDB_RETURN_IF_ERROR(begin());  // LMDB may have marked the transaction failed
    }
    if (!all.empty() && skipped == all.size())
      return Status::FailedPrecondition("the file's pages cannot be checked (its map not located): salvage reads nothing unchecked");
    return Status::OK();
  }
  Status begin() {
    txn_.reset();
    auto t = env_.begin_read();
    if (!t.ok()) return t.status();
    txn_.emplace(std::move(t).value());
    return Status::OK();
  }
  Result<std::string_view> get(const storage::Table& table, std::string_view key) {
    if (!txn_) MOCAPDB_RETURN_IF_ERROR(begin());
    if (damaged_.count(table.dbi())) {
      storage::PageCheck path;
      if (Status checked = txn_->check_path(table.name(), key, path); !checked.ok()) {
        if (Status again = begin(); !again.ok()) return again;  // LMDB may have marked the transaction failed
        return checked;
      }
      if (!path.problems.empty()) return Status::Corruption(path.problems.front());
      if (path.skipped)  // not checked: a damaged table is never read unchecked
        return Status::Corruption(std::string(table.name()) + ": the lookup's pages could not be checked (the map not located)");
    }
    auto v = txn_->get(table, key);
    if (!v.ok() && !v.status().IsNotFound()) {
      const Status failed = v.status();
      if (Status again = begin(); !again.ok()) return again;
      return failed;
    }
    return v;
  }
  // The largest u64 key of a table (0 when empty or unreadable): only its
  // last leaf is read.
  ClipId last_id(const storage::Table& table) {
    if (!txn_ && !begin().ok()) return 0;
    if (damaged_.count(table.dbi())) {  // the cursor below follows the rightmost path: check that one
      storage::PageCheck path;
      if (!txn_->check_path(table.name(), std::string(9, '\xff'), path).ok()) {
        (void)begin();
        return 0;
      }
      if (!path.problems.empty() || path.skipped) return 0;
    }
    ClipId id = 0;
    {
      auto c = txn_->cursor(table.with_seal(storage::SealMode::kNone));
      if (c.last())
        if (auto k = storage::decode_u64(c.key()); k.ok()) id = *k;
      if (c.status().ok()) return id;
    }
    (void)begin();
    return id;
  }

 private:
  storage::Environment& env_;
  std::optional<storage::ReadTxn> txn_;
  std::set<unsigned int> damaged_;  // dbis of the tables that failed their page check
};

// What the source holds beside its clips, read once.
struct SourceMeta {
  std::optional<db::StateRec> state;
  std::optional<db::ParamsRec> params;
  std::shared_ptr<const db::EmbeddingModel> model;  // kept model, or null
  std::string model_bytes;                          // its record as stored (unsealed)
};

SourceMeta read_meta(SourceReader& txn, const Tables& src, const SalvageOptions& options,
                     SalvageReport& report) {
  SourceMeta meta;
  if (auto b = txn.get(src.meta, db::kMetaState); !b.ok()) {
    report.problems.push_back("meta/state: " + b.status().ToString());
  } else if (auto s = db::decode_state(*b); !s.ok()) {
    report.problems.push_back("meta/state: " + s.status().ToString());
  } else {
    meta.state = *s;
  }
  if (auto b = txn.get(src.meta, db::kMetaParams); !b.ok()) {
    report.problems.push_back("meta/params: " + b.status().ToString());
  } else if (auto p = db::decode_params(*b); !p.ok()) {
    report.problems.push_back("meta/params: " + p.status().ToString());
  } else {
    meta.params = *p;
  }
  if (!options.keep_model || !meta.state || meta.state->model_version == 0) return meta;
  const std::uint32_t version = meta.state->model_version;
  const std::string context = "models/" + std::to_string(version);
  if (!meta.params) {
    report.problems.push_back(context + ": not kept (the distance parameters it was built with are damaged)");
    return meta;
  }
  auto bytes = txn.get(src.models, storage::encode_u32(version));
  if (!bytes.ok()) {
    report.problems.push_back(context + ": not kept: " + bytes.status().ToString());
    return meta;
  }
  meta.model_bytes.assign(bytes->data(), bytes->size());
  const int threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  auto model = db::EmbeddingModel::decode(meta.model_bytes, context, threads);
  if (!model.ok()) {
    report.problems.push_back(context + ": not kept: " + model.status().ToString());
    meta.model_bytes.clear();
    return meta;
  }
  meta.model = *model;
  return meta;
}

// One clip record read: kept in `clips` when it decodes under its own id,
// else a Lost entry.
void take_clip_record(ClipId id, const Status& read, std::string_view bytes, std::map<ClipId, ClipInfo>& clips,
                      std::map<ClipId, SalvageReport::Lost>& lost) {
  if (!read.ok()) {  // a seal's message names the record; LMDB's names a key in hex
    const std::string label = id_label(db::table::kClips, id);
    const std::string what = read.ToString();
    lost[id] = {id, "", what.find(label + ":") != std::string::npos ? what : label + ": " + what};
    return;
  }
  auto info = db::decode_clip(bytes, id_label(db::table::kClips, id));
  if (!info.ok())
    lost[id] = {id, "", info.status().ToString()};
  else if (info->id != id)
    lost[id] = {id, "", id_label(db::table::kClips, id) + ": the record names clip " + std::to_string(info->id)};
  else
    clips.emplace(id, std::move(info).value());
}

// Ids probed when the state record is damaged and the tables' last keys
// are the only bound (a damaged key could name any id).
constexpr ClipId kMaxProbedId = ClipId{1} << 26;

// The clip records that decode, and a Lost entry for every other clip id
// the per-clip tables name: every id from 1 to the state's last (or, with
// the state damaged, the largest key of the clip, motion and features
// tables) is looked up.
std::map<ClipId, ClipInfo> read_clip_records(SourceReader& txn, const Tables& src,
                                             const std::optional<db::StateRec>& state,
                                             std::map<ClipId, SalvageReport::Lost>& lost, SalvageReport& report,
                                             ClipId& highest) {
  highest = 0;
  if (state) {
    highest = state->next_clip_id - 1;
  } else {
    for (const auto& table : {src.clips, src.motion, src.features}) highest = std::max(highest, txn.last_id(table));
    if (highest == 0)
      report.problems.push_back("clips: with the state record damaged, no table gave its largest id: none looked for");
    if (highest > kMaxProbedId) {
      report.problems.push_back("clips: the largest stored key names clip " + std::to_string(highest) +
                                ", with the state record damaged: clips above " + std::to_string(kMaxProbedId) +
                                " not looked for");
      highest = kMaxProbedId;
    }
  }
  std::map<ClipId, ClipInfo> clips;
  for (ClipId id = 1; id != 0 && id <= highest; ++id) {
    const std::string key = storage::encode_u64(id);
    auto v = txn.get(src.clips, key);
    if (!v.status().IsNotFound()) {
      take_clip_record(id, v.status(), v.ok() ? *v : std::string_view(), clips, lost);
      continue;
    }
    // No clip record: a motion or features record left without it has lost
    // its name, tags and joint map with it.
    for (auto [name, table] :
         {std::pair{db::table::kMotion, src.motion}, std::pair{db::table::kFeatures, src.features}}) {
      if (txn.get(table.with_seal(storage::SealMode::kNone), key).status().IsNotFound()) continue;
      lost[id] = {id, "", id_label(db::table::kClips, id) + ": missing (its " + std::string(name) + " remains)"};
      break;
    }
  }
  return clips;
}

// One intact clip made ready for insert_prepared, or the reason it is lost.
Result<PreparedClip> prepare_stored(SourceReader& txn, const Tables& src, const ClipInfo& info,
                                    const features::FeatureOptions& features, const db::EmbeddingModel* model,
                                    SalvageReport& report) {
  const std::string key = storage::encode_u64(info.id);
  PreparedClip p;
  p.info = info;
  p.info.model_version = 0;
  p.keep_id = info.id;
  p.keep_imported_unix = info.imported_unix;
  p.path = info.source.empty() ? fs::path(info.name) : fs::path(info.source);
  auto mb = txn.get(src.motion, key);
  if (!mb.ok())
    return mb.status().IsNotFound() ? Status::Corruption(id_label(db::table::kMotion, info.id) + ": missing")
                                    : mb.status();
  p.bytes = mb->size();
  auto motion = db::decode_motion(*mb, id_label(db::table::kMotion, info.id));
  if (!motion.ok()) return motion.status();
  MOCAPDB_RETURN_IF_ERROR(db::check_motion_fits_clip(info, *motion, info.id));
  p.motion = std::move(motion).value();
  p.format = static_cast<std::uint8_t>(p.motion.format);

  double stored_fps = 0;
  if (auto fb = txn.get(src.features, key); fb.ok()) {
    auto f = db::decode_features(*fb, id_label(db::table::kFeatures, info.id));
    if (f.ok() && f->dims == features::kFeatureDim && f->frames > 0) {
      stored_fps = f->fps;
      if (f->fps == features.fps) p.features = std::move(f).value();
    }
  }
  if (p.features.frames == 0) {  // damaged, missing, or at another rate than the copy's
    auto made = db::features_from_motion(info, p.motion, features, stored_fps);
    if (!made.ok()) return made.status();
    p.features = std::move(made).value();
    ++report.features_recomputed;
  }
  p.bytes += p.features.values.size() * sizeof(float);

  if (model != nullptr) {
    if (auto eb = txn.get(src.embeddings, key); eb.ok()) {
      auto e = db::decode_embedding(*eb, id_label(db::table::kEmbeddings, info.id));
      // An embedding without its trimmed start is remade (embed() gives it).
      if (e.ok() && e->model_version == model->version() && e->dims == model->dims() && e->frames > 0 &&
          e->trim_begin != kUnknownTrimBegin) {
        db::Embedded kept;
        kept.values = std::move(e->values);
        kept.frames = e->frames;
        kept.dims = e->dims;
        kept.residual_mean = e->residual_mean;
        kept.residual_max = e->residual_max;
        kept.trim_begin = e->trim_begin;
        p.embedded = std::move(kept);
        p.embedded_with = model->version();
        ++report.embeddings_reused;
      }
    }
  }
  return p;
}

void remove_database_files(const fs::path& file) {
  std::error_code ec;
  fs::remove(file, ec);
  fs::remove(fs::path(file.string() + "-lock"), ec);
}

// dest's name given to the finished copy, never over a file that appeared
// meanwhile (EEXIST), then made durable.
Status publish(const fs::path& tmp, const fs::path& dest) {
  if (const int err = storage::rename_no_replace(tmp, dest); err != 0) {
    if (err == EEXIST) return Status::AlreadyExists(dest.string() + ": already exists");
    return Status::IOError(dest.string() + ": " + std::strerror(err));
  }
  remove_database_files(tmp);  // its -lock file
  storage::fsync_parent_dir(dest);
  return Status::OK();
}

Status write_copy(SourceReader& txn, const Tables& src, const SourceMeta& meta,
                  const std::map<ClipId, ClipInfo>& clips, std::map<ClipId, SalvageReport::Lost>& lost,
                  ClipId highest, const fs::path& tmp, const SalvageOptions& options, SalvageReport& report) {
  Options o;
  o.create_if_missing = true;
  auto opened = DatabaseImpl::open_impl(tmp, o);
  if (!opened.ok()) return opened.status();
  auto& copy = static_cast<DatabaseImpl&>(**opened);
  features::FeatureOptions features;
  if (meta.model) features = meta.model->spec().features;
  if (meta.model) {
    MOCAPDB_RETURN_IF_ERROR(copy.write_with_state([&](storage::WriteTxn& w, db::StateRec& s) -> Status {
      const std::uint32_t need = std::max(db::kFormatCreate, db::format_needed(*meta.model, *meta.params));
      MOCAPDB_RETURN_IF_ERROR(w.put(copy.tables().meta, db::kMetaFormat, db::encode_format(need)));
      MOCAPDB_RETURN_IF_ERROR(
          w.put(copy.tables().models, storage::encode_u32(meta.model->version()), meta.model_bytes));
      MOCAPDB_RETURN_IF_ERROR(w.put(copy.tables().meta, db::kMetaParams, db::encode_params(*meta.params)));
      s.model_version = meta.model->version();
      return Status::OK();
    }));
    report.model_version = meta.model->version();
  }
  // Batches of about batch_bytes: each prepared outside the write, then
  // written in one transaction (re-runnable: it only reads the batch).
  auto it = clips.begin();
  while (it != clips.end()) {
    std::vector<PreparedClip> batch;
    std::uint64_t bytes = 0;
    for (; it != clips.end() && (batch.empty() || bytes < options.batch_bytes); ++it) {
      auto p = prepare_stored(txn, src, it->second, features, meta.model.get(), report);
      if (!p.ok()) {
        lost[it->first] = {it->first, it->second.name, p.status().ToString()};
        continue;
      }
      bytes += p->bytes;
      batch.push_back(std::move(p).value());
    }
    std::vector<SalvageReport::Lost> refused;
    MOCAPDB_RETURN_IF_ERROR(copy.write_with_state([&](storage::WriteTxn& w, db::StateRec& s) -> Status {
      refused.clear();
      for (const auto& p : batch) {
        const Status one = copy.insert_prepared(w, s, p, nullptr);
        if (one.code() == Status::Code::kAlreadyExists) {  // the same content under another id: kept once
          refused.push_back({p.keep_id, p.info.name, one.ToString()});
          continue;
        }
        if (!one.ok()) return one.WithContext("clip " + std::to_string(p.keep_id));
      }
      return Status::OK();
    }));
    report.clips_salvaged += batch.size() - refused.size();
    for (auto& r : refused) lost[r.id] = std::move(r);
  }
  // The copy never reuses an id the source handed out: the state's next id,
  // or with the state damaged, one past every id found (lost ones too; an
  // id removed above the largest stored key cannot be known then).
  ClipId next = meta.state ? meta.state->next_clip_id : highest + 1;
  if (!lost.empty()) next = std::max(next, lost.rbegin()->first + 1);
  return copy.write_with_state([&](storage::WriteTxn&, db::StateRec& s) -> Status {
    s.next_clip_id = std::max(s.next_clip_id, next);
    return Status::OK();
  });
}

}  // namespace

Result<SalvageReport> salvage_database(const fs::path& source, const fs::path& dest, const SalvageOptions& options) {
  const double t0 = now();
  SalvageReport report;
  std::error_code ec;
  const fs::file_status there = fs::symlink_status(dest, ec);
  if (there.type() == fs::file_type::none) return Status::IOError(dest.string() + ": " + ec.message());
  if (there.type() != fs::file_type::not_found) return Status::AlreadyExists(dest.string() + ": already exists");
  const fs::path dir = dest.parent_path().empty() ? fs::path(".") : dest.parent_path();
  if (!fs::is_directory(dir, ec)) return Status::NotFound(dir.string() + ": no such folder");
  // The copy is never the source. It is written as DEST.salvage-PID-N, a
  // snapshot restored from a damaged source as DEST.snapshot-PID-N (private
  // names, created exclusively: two salvages into one folder never share
  // one), and both are removed when salvage returns.
  const auto canonical = [](const fs::path& p) {
    std::error_code e;
    fs::path c = fs::weakly_canonical(p, e);
    return e ? fs::absolute(p, e).lexically_normal() : c;
  };
  if (canonical(dest) == canonical(source))
    return Status::InvalidArgument("salvage writes a new file: " + dest.string() + " must not be the source");
  fs::path restored;

  storage::EnvOptions eo;
  eo.read_only = true;
  eo.create_if_missing = false;
  // A damaged meta page (LMDB would not open the file): read a copy whose
  // meta pages are rebuilt from the one that holds, beside the copy (removed
  // after the environment reading it is closed: declared before it).
  struct Cleanup {
    const fs::path* file = nullptr;
    ~Cleanup() {
      if (file != nullptr) remove_database_files(*file);
    }
  } cleanup;
  auto env = storage::Environment::open(source, eo);
  if (!env.ok() && env.status().IsCorruption()) {
    // LMDB cannot read the file as it is: a meta page, a file cut short, the
    // newest snapshot's catalog. Read a copy opening the snapshot that holds.
    const Status refused = env.status();
    const bool meta_damaged = !storage::check_meta_pages(source).ok();
    Result<storage::MetaRestore> r = Status::Aborted("not run");
    for (int attempt = 0; attempt < 100; ++attempt) {  // restore_snapshot creates its copy exclusively
      restored = storage::private_name(dest, "snapshot");
      r = storage::restore_snapshot(source, restored);
      if (r.ok() || r.status().code() != Status::Code::kAlreadyExists) break;
    }
    if (!r.ok()) {
      if (meta_damaged) return r.status();
      return r.status().WithContext(refused.message() + "; no snapshot of it could be restored");
    }
    cleanup.file = &restored;
    report.meta_damage = r->damage;
    if (!meta_damaged) report.open_damage = refused.message();
    report.meta_page_used = r->used;
    report.snapshot_txnid = r->txnid;
    if (r->grown_to > r->source_bytes) report.bytes_missing = r->grown_to - r->source_bytes;
    std::string what = (meta_damaged ? "the meta pages: " + r->damage : "the file cannot be read as it is: " + refused.message()) +
                       "; read from meta page " + std::to_string(r->used) + "'s snapshot (transaction " +
                       std::to_string(r->txnid) + (r->mended ? ", LMDB's constants in it mended" : "") +
                       (r->free_list_dropped ? ", without its free list" : "") +
                       (r->whole_file_checks ? "" : ", its pages damaged too") + ")";
    if (report.bytes_missing != 0)
      what += "; the file ends " + std::to_string(report.bytes_missing) +
              " bytes before that snapshot's last page: what lay there is lost";
    if (!r->other_read)
      what += "; the other page is past the file's end";
    else if (r->other_free_key > r->txnid)
      what += ": the other page's free list ends at transaction " + std::to_string(r->other_free_key) +
              ", a later commit, which is not in the copy";
    else if (r->txnid == r->other_txnid + 1 || (r->other_free_key != 0 && r->txnid == r->other_free_key + 1))
      what += report.bytes_missing != 0 ? ": the last commit, but for what lay past the file's end" : ": the last commit, nothing lost";
    else if (r->other_txnid == r->txnid + 1)
      what += ": the newer commit, transaction " + std::to_string(r->other_txnid) + ", is not in the copy";
    else
      what += "; the other page's id reads " + std::to_string(r->other_txnid) +
              ": if it held a newer commit, that commit is not in the copy";
    report.problems.push_back(std::move(what));
    // A copy grown past the source's end: its pages there are outside the file to every check.
    if (r->grown_to != 0) eo.readable_bytes = r->source_bytes;
    env = storage::Environment::open(restored, eo);
  }
  if (!env.ok()) return env.status();
  auto handles = Tables::open_handles(**env);
  if (!handles.ok())
    return handles.status().IsNotFound()
               ? Status::NotSupported(source.string() + ": not a mocapdb database (tables missing)")
               : handles.status();
  SourceReader txn(**env);
  MOCAPDB_RETURN_IF_ERROR(txn.begin());
  // Every table's pages checked first: the format record below is read around damage too.
  MOCAPDB_RETURN_IF_ERROR(txn.find_damaged_tables(*handles, report));

  // The format says how records are sealed; a damaged format record is read
  // as a sealed file's (every new file is), so nothing unsealed is trusted.
  storage::SealMode mode = storage::SealMode::kRequire;
  if (auto f = txn.get(handles->meta.with_seal(storage::SealMode::kAccept).unchecked(), db::kMetaFormat); !f.ok()) {
    report.problems.push_back("meta/format: " + f.status().ToString());
  } else if (auto v = db::decode_format(*f); !v.ok()) {
    report.problems.push_back("meta/format: " + v.status().ToString());
  } else if (*v < db::kFormatOldest || *v > db::kFormatVersion) {
    return Status::NotSupported("database format " + std::to_string(*v) + ", this build reads formats " +
                                std::to_string(db::kFormatOldest) + ".." + std::to_string(db::kFormatVersion));
  } else {
    report.source_format = *v;
    if (*v < db::kFormatSealed) mode = storage::SealMode::kAccept;
  }
  Tables src = *handles;
  src.set_seals(mode);
  for (storage::Table* t : {&src.meta, &src.clips, &src.checksums, &src.motion, &src.features, &src.embeddings,
                            &src.models, &src.index, &src.refdist, &src.far, &src.near, &src.refseq, &src.tags})
    *t = t->unchecked();  // a table with a damaged page is read around it, not refused

  const SourceMeta meta = read_meta(txn, src, options, report);
  std::map<ClipId, SalvageReport::Lost> lost;
  ClipId highest = 0;
  const std::map<ClipId, ClipInfo> clips = read_clip_records(txn, src, meta.state, lost, report, highest);

  auto own = storage::create_private_file(dest, "salvage");
  if (!own.ok()) return own.status();
  const fs::path tmp = *own;
  Status written = write_copy(txn, src, meta, clips, lost, highest, tmp, options, report);
  if (written.ok()) written = publish(tmp, dest);
  if (!written.ok()) {
    remove_database_files(tmp);
    return written;
  }
  report.clips_found = clips.size() + std::count_if(lost.begin(), lost.end(), [&](const auto& l) {
                         return !clips.count(l.first);
                       });
  for (auto& [id, l] : lost) report.lost.push_back(std::move(l));
  report.seconds = now() - t0;
  return report;
}

}  // namespace mocapdb
