// The import pipeline: parallel parse -> map -> features (-> embed) outside
// any transaction, then batched write transactions.
#include <algorithm>
#include <atomic>
#include <map>
#include <new>
#include <set>
#include <chrono>
#include <iterator>
#include <system_error>
#include <thread>

#include "engine/core/worker_threads.h"
#include "engine/db/database_impl.h"
#include "engine/features/features.h"
#include "engine/io/asf_amc_reader.h"
#include "engine/io/bvh_reader.h"
#include "engine/io/file_text.h"
#include "engine/io/motion_reader.h"
#include "engine/skeleton/joint_mapping.h"

namespace mocapdb::db {
namespace {

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

std::string lower_ext(const std::filesystem::path& p) {
  std::string e = p.extension().string();
  for (auto& c : e) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return e;
}

}  // namespace

std::uint64_t content_hash(std::string_view bytes, std::uint64_t seed) {
  std::uint64_t h = seed;
  for (unsigned char c : bytes) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

Result<PrepareContext> make_prepare_context(const ImportOptions& options, double fps,
                                            std::shared_ptr<const EmbeddingModel> model) {
  PrepareContext ctx;
  auto tags = TagRulesCompiled::compile(options.tags);
  if (!tags.ok()) return tags.status();
  ctx.tags = std::move(tags).value();
  if (options.mapping_file) {
    auto m = skeleton::load_mapping_file(*options.mapping_file);
    if (!m.ok()) return m.status();
    ctx.mapping = *m;
  }
  ctx.asf = options.asf;
  ctx.features.fps = fps;
  if (model) ctx.features = model->spec().features;
  ctx.model = std::move(model);
  return ctx;
}

namespace {

// Everything after parsing: mapping, features, metadata, tags, embedding.
// `source` names the clip in errors and in ClipInfo::source.
Result<PreparedClip> finish_prepare(PreparedClip p, std::uint64_t hash, const std::string& name,
                                    const std::string& source, const PrepareContext& ctx) {
  auto mapping = skeleton::map_to_canonical(p.motion, source, ctx.mapping ? &*ctx.mapping : nullptr);
  if (!mapping.ok()) return mapping.status();
  auto feats = features::compute_features(p.motion, *mapping, ctx.features);
  if (!feats.ok()) return feats.status().WithContext(source);
  if (feats->frames == 0) return Status::InvalidArgument(source + ": clip has no frames after resampling");
  p.features.frames = feats->frames;
  p.features.dims = features::kFeatureDim;
  p.features.fps = ctx.features.fps;
  p.features.values = std::move(feats->values);
  p.format = static_cast<std::uint8_t>(p.motion.format);
  ClipInfo& info = p.info;
  info.name = name;
  info.source = source;
  info.format = p.motion.format == io::SourceFormat::kAsfAmc ? "asf/amc" : "bvh";
  info.fps = p.motion.fps();
  info.frames = p.motion.frame_count;
  info.joints = static_cast<std::uint32_t>(p.motion.joints.size());
  info.checksum = hash;
  info.convention = mapping->convention;
  info.joint_map.assign(mapping->joint_index.begin(), mapping->joint_index.end());
  info.height_m = feats->height_m;
  info.tags = ctx.tags.tags_for(std::filesystem::path(source));
  // Checked before anything is written: a bad value (a file stem too long for
  // a tag, say) fails this file only, never a write midway.
  for (const auto& [k, v] : info.tags) MOCAPDB_RETURN_IF_ERROR(check_tag(k, v).WithContext(source));
  if (ctx.model) {
    auto e = ctx.model->embed(p.features.values.data(), p.features.frames);
    if (!e.ok()) return e.status().WithContext(source);
    p.embedded = std::move(e).value();
    p.embedded_with = ctx.model->version();
  }
  return p;
}

}  // namespace

Result<PreparedClip> prepare_clip(const std::filesystem::path& file, const PrepareContext& ctx) {
  PreparedClip p;
  p.path = file;
  const std::string ext = lower_ext(file);
  if (ext != ".bvh" && ext != ".amc") {  // its refusal: an .asf skeleton, an unknown type
    auto motion = io::read_motion_file(file, ctx.asf);
    if (!motion.ok()) return motion.status();
  }
  // Read once (a regular file only: a FIFO could be read forever): the
  // bytes hashed are the bytes parsed, even if the file changes meanwhile.
  auto bytes = io::read_file_text(file);
  if (!bytes.ok()) return bytes.status();
  p.bytes = bytes->size();
  std::uint64_t hash = content_hash(*bytes);
  Result<io::Motion> motion = Status::Aborted("not read");
  if (ext == ".bvh") {
    motion = io::parse_bvh(*bytes, file.string());
  } else {
    // The skeleton is part of the clip's identity: hash the ASF too.
    auto asf = ctx.asf ? Result<std::filesystem::path>(*ctx.asf) : io::find_asf_for_amc(file);
    if (!asf.ok()) return asf.status();
    auto asf_bytes = io::read_file_text(*asf);
    if (!asf_bytes.ok()) return asf_bytes.status();
    hash = content_hash(*asf_bytes, hash);
    motion = io::parse_asf_amc(*asf_bytes, *bytes, asf->string(), file.string());
  }
  if (!motion.ok()) return motion.status();
  p.motion = std::move(motion).value();
  return finish_prepare(std::move(p), hash, file.stem().string(), file.string(), ctx);
}

Result<PreparedClip> prepare_bvh_text(std::string_view text, const std::string& name, const PrepareContext& ctx) {
  if (name.empty()) return Status::InvalidArgument("insert_bvh_text: the clip needs a name");
  PreparedClip p;
  p.path = name;
  p.bytes = text.size();
  auto motion = io::parse_bvh(text, name);
  if (!motion.ok()) return motion.status();
  p.motion = std::move(motion).value();
  return finish_prepare(std::move(p), content_hash(text), std::filesystem::path(name).stem().string(), name, ctx);
}

}  // namespace mocapdb::db

namespace mocapdb {

Result<FileCheck> check_clip_file(const std::filesystem::path& file, const ImportOptions& options) {
  auto ctx = db::make_prepare_context(options, features::FeatureOptions{}.fps, nullptr);
  if (!ctx.ok()) return ctx.status();
  auto prepared = db::prepare_clip(file, *ctx);
  if (!prepared.ok()) return prepared.status();
  FileCheck check;
  check.info = std::move(prepared->info);
  for (std::uint32_t joint : check.info.joint_map) check.mapped_joints.push_back(prepared->motion.joints.at(joint).name);
  return check;
}

}  // namespace mocapdb

namespace mocapdb::db {

Status DatabaseImpl::import_batch(std::vector<PreparedClip>& prepared, ImportReport& report, bool strict) {
  if (prepared.empty()) return Status::OK();  // every file failed: nothing to write, the file untouched
  std::vector<ClipId> ids;
  std::vector<std::string> dups;
  std::size_t embedded = 0, indexed = 0;
  // A batch of duplicates only is rolled back, so the file (and its
  // generation, which readers' cached states follow) stays as it was.
  static const std::string kNothingNew = "import: nothing new in this batch";
  // Nothing allocates after the commit (reserved here, moved in below), so
  // running out of memory never hides a committed batch from the report.
  report.inserted.reserve(report.inserted.size() + prepared.size());
  report.duplicates.reserve(report.duplicates.size() + prepared.size());
  ids.reserve(prepared.size());
  dups.reserve(prepared.size());
  Status s = write_with_state([&](storage::WriteTxn& txn, StateRec& state) -> Status {
    ids.clear();  // the callback may be re-run after map growth
    dups.clear();
    embedded = indexed = 0;
    for (const auto& p : prepared) {
      ClipId id = 0;
      Status one = insert_prepared(txn, state, p, &id);
      if (one.code() == Status::Code::kAlreadyExists) {
        if (strict) return one;
        dups.push_back(p.path.string());
        continue;
      }
      MOCAPDB_RETURN_IF_ERROR(one);
      ids.push_back(id);
      if (state.model_version) ++embedded;
      if (state.index_version) ++indexed;
    }
    return ids.empty() ? Status::Aborted(kNothingNew) : Status::OK();
  });
  if (s.code() == Status::Code::kAborted && s.message() == kNothingNew) s = Status::OK();
  if (!s.ok()) return s;
  report.inserted.insert(report.inserted.end(), ids.begin(), ids.end());
  report.duplicates.insert(report.duplicates.end(), std::make_move_iterator(dups.begin()),
                           std::make_move_iterator(dups.end()));
  report.embedded += embedded;
  report.indexed += indexed;
  return Status::OK();
}

Result<ImportReport> DatabaseImpl::import(std::span<const std::filesystem::path> files, const ImportOptions& options,
                                          const ProgressFn& progress, ImportReport* partial) {
  ImportReport local;
  ImportReport& report = partial ? *partial : local;
  report = ImportReport{};
  std::size_t unwritten_from = 0;  // the files before it are stored, duplicates or failed
  auto r = out_of_memory_is_status("import", [&]() -> Result<ImportReport> {
    MOCAPDB_RETURN_IF_ERROR(import_files(files, options, progress, report, unwritten_from));
    return partial ? report : std::move(local);
  });
  // Out of memory midway: the files not written, as the other stops name
  // them (best effort: this may run out of memory too).
  if (r.status().code() == Status::Code::kResourceExhausted && !options.strict && report.not_written.empty()) {
    try {
      std::set<std::string> failed;
      for (const auto& f : report.failures) failed.insert(f.file);
      for (std::size_t i = unwritten_from; i < files.size(); ++i)
        if (!failed.count(files[i].string())) report.not_written.push_back(files[i].string());
    } catch (const std::bad_alloc&) {
      report.not_written.clear();
    }
  }
  return r;
}

namespace {

bool cancelled(const ImportOptions& options) { return cancel_requested(options.cancel); }

// The manifest's coverage of the given files (ImportReport's
// without_manifest_row and unused_manifest_rows).
void report_manifest_coverage(const Manifest& manifest, std::span<const std::filesystem::path> files,
                              ImportReport& report) {
  std::map<std::size_t, std::string> unused = manifest.row_names();
  for (const auto& file : files) {
    if (const std::size_t line = manifest.line_for(file))
      unused.erase(line);
    else
      report.without_manifest_row.push_back(file.string());
  }
  for (auto& [line, name] : unused) report.unused_manifest_rows.push_back(std::move(name));
}

bool is_amc(const std::filesystem::path& file) { return lower_ext(file) == ".amc"; }

}  // namespace

Status DatabaseImpl::import_files(std::span<const std::filesystem::path> files, const ImportOptions& options,
                                  const ProgressFn& progress, ImportReport& report, std::size_t& unwritten_from) {
  if (options_.read_only) return Status::FailedPrecondition("database opened read-only");
  const double t0 = now();
  std::shared_ptr<const EmbeddingModel> m;
  {
    auto txn = env_->begin_read();
    if (!txn.ok()) return txn.status();
    auto st = search_state(*txn);
    if (st.status().IsCorruption())
      return st.status().WithContext(
          "import (verify lists every damaged record; rm ID removes a clip whose record is damaged, build mends a "
          "damaged index or embedding, salvage writes the intact clips into a new file)");
    if (!st.ok()) return st.status();
    m = (*st)->model;
  }
  if (options.asf) {  // checked once here: a missing ASF would otherwise fail every .amc file alike
    auto asf = io::read_file_text(*options.asf);
    std::error_code ec;
    if (!asf.ok() && !std::filesystem::exists(*options.asf, ec))
      return Status::NotFound("ASF " + options.asf->string() + ": no such file");
    if (!asf.ok()) return asf.status().WithContext("ASF");
  }
  auto ctx = make_prepare_context(options, features::FeatureOptions{}.fps, m);
  if (!ctx.ok()) return ctx.status();
  if (const Manifest* manifest = ctx->tags.manifest()) report_manifest_coverage(*manifest, files, report);
  if (options.asf && std::none_of(files.begin(), files.end(), is_amc))
    report.warnings.push_back("ASF " + options.asf->string() + " unused: no .amc file among the " +
                              std::to_string(files.size()) + " given");
  const int jobs = options.jobs > 0 ? options.jobs : threads();
  const std::size_t batch = options.strict ? files.size() : std::max<std::size_t>(1, options.batch);
  std::atomic<std::size_t> done{0};
  double parse_seconds = 0;
  auto finish = [&] {
    report.seconds_parse = parse_seconds;
    report.seconds_total = now() - t0;
  };
  // The import stops: `unwritten` (a batch's readable files) and the files
  // from `from` on are not written.
  auto stop = [&](const std::vector<PreparedClip>& unwritten, std::size_t from, const Status& why) {
    if (!options.strict) {  // strict: the import as a whole was refused
      for (const auto& p : unwritten) report.not_written.push_back(p.path.string());
      for (std::size_t i = from; i < files.size(); ++i) report.not_written.push_back(files[i].string());
    }
    finish();
    if (report.inserted.empty()) return why;
    const std::string kept = std::to_string(report.inserted.size()) + " clips of its earlier batches";
    if (why.code() == Status::Code::kCancelled)
      return Status::Cancelled("import cancelled; the " + kept + " stay committed");
    return why.WithContext("import stopped after the " + kept + " were committed (they stay)");
  };
  const Status kCancelled = Status::Cancelled("import cancelled");
  for (std::size_t begin = 0; begin < files.size(); begin += batch) {
    const std::size_t end = std::min(files.size(), begin + batch);
    if (cancelled(options)) return stop({}, begin, kCancelled);
    std::vector<std::optional<Result<PreparedClip>>> slots(end - begin);
    std::atomic<std::size_t> next{begin};
    const double tp = now();
    auto worker = [&] {
      for (std::size_t i; !cancelled(options) && (i = next.fetch_add(1)) < end;) {
        slots[i - begin].emplace(prepare_clip(files[i], *ctx));
        ++done;
      }
    };
    run_worker_threads(jobs, [&](int) { worker(); });
    parse_seconds += now() - tp;
    if (progress) progress(ImportProgress{done.load(), files.size()});
    std::vector<PreparedClip> good;
    std::vector<ImportReport::Failure> failed;
    for (std::size_t i = 0; i < slots.size(); ++i) {
      if (!slots[i]) continue;  // cancelled before it was read
      auto& r = *slots[i];
      if (r.ok()) {
        report.bytes_parsed += r->bytes;
        good.push_back(std::move(r).value());
      } else {
        failed.push_back({files[begin + i].string(), r.status().message()});
      }
    }
    if (cancelled(options)) return stop({}, begin, kCancelled);  // this batch's files too, read or not
    report.failures.insert(report.failures.end(), failed.begin(), failed.end());
    if (options.strict && !report.failures.empty()) {
      finish();
      return Status::InvalidArgument(report.failures.front().error + " (strict: nothing imported)");
    }
    Status s = import_batch(good, report, options.strict);
    if (!s.ok()) return stop(good, end, s);
    unwritten_from = end;
  }
  finish();
  return Status::OK();
}

}  // namespace mocapdb::db
