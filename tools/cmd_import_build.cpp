// import and build.
#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <iostream>
#include <random>
#include <string>

#include "cli.h"

namespace mocapdb::cli {
namespace {

struct ImportArgs {
  std::string db;
  std::vector<std::string> inputs;
  std::vector<std::string> tags;
  std::string name_pattern, manifest, asf, mapping;
  bool strict = false, json_out = false;
  int jobs = 0;
};

namespace fs = std::filesystem;

void remove_database_files(const std::string& path) {
  std::error_code ignored;
  fs::remove(path, ignored);
  fs::remove(path + "-lock", ignored);
}

// Renames `from` to `to` unless `to` exists (false then). A file system
// without RENAME_NOREPLACE gets a hard link and an unlink instead.
bool publish_new(const std::string& from, const std::string& to) {
  if (::renameat2(AT_FDCWD, from.c_str(), AT_FDCWD, to.c_str(), RENAME_NOREPLACE) == 0) return true;
  if (errno == EINVAL || errno == ENOSYS || errno == ENOTSUP) {
    if (::link(from.c_str(), to.c_str()) == 0) {
      ::unlink(from.c_str());
      return true;
    }
  }
  if (errno == EEXIST) return false;
  throw CommandError{"cannot name the new database " + to + " (the imported clips are in " + from +
                     "): " + std::strerror(errno)};
}

// A random part for private names (random_device may throw where the
// system has no source: the clock then, the exclusive create still decides).
std::uint64_t name_noise() {
  try {
    return std::random_device{}();
  } catch (...) {
    return static_cast<std::uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count());
  }
}

struct ImportRun {
  Result<ImportReport> report = Status::Aborted("not run");
  ImportReport partial;           // what was done, also when report is an error
  std::uint64_t clips_after = 0;  // clips the file holds when the import ends (committed batches)
};

ImportRun import_into(const std::string& path, const std::vector<fs::path>& files, const ImportOptions& opts) {
  Options o;
  o.create_if_missing = true;
  auto db = open_or_fail(path, o);
  Progress progress("import");
  ImportRun run;
  run.report = db->import(
      files, opts, [&](const ImportProgress& p) { progress.update(p.done, p.total); }, &run.partial);
  progress.finish();
  auto s = db->stats();
  run.clips_after = s.ok() ? s->clips : 1;  // unknown: keep the file
  return run;
}

// A first import (no file at DB) writes a private file beside it, named
// DB.import-PID-N, and gives it DB's name only once it holds a clip: a failed
// first import leaves no file behind (as a failed later one leaves the file
// as it was), and no other process can have opened the private file, so
// removing it loses nobody's clips. When another process created DB in the
// meantime, the private file goes and the files are imported into DB
// (clips that process stored from the same files are duplicates there).
ImportRun first_import(const std::string& db, const std::vector<fs::path>& files, const ImportOptions& opts) {
  // A name no other process uses (O_EXCL; the pid and a random part, as
  // processes of other pid namespaces may share the folder): never removed
  // before use. The mode is the one LMDB and compact give a file.
  std::string own;
  for (int attempt = 0;; ++attempt) {
    own = db + ".import-" + std::to_string(::getpid()) + "-" + std::to_string(name_noise() % 1000000);
    const int fd = ::open(own.c_str(), O_CREAT | O_EXCL | O_WRONLY | O_CLOEXEC, 0664);
    if (fd >= 0) {
      ::close(fd);  // LMDB makes a new database of the empty file
      break;
    }
    if (errno != EEXIST || attempt == 100) throw CommandError{db + ": cannot create " + own + ": " + std::strerror(errno)};
  }
  ImportRun run;
  try {
    run = import_into(own, files, opts);
  } catch (...) {
    remove_database_files(own);
    throw;
  }
  if (run.clips_after == 0) {
    remove_database_files(own);
  } else if (publish_new(own, db)) {
    std::error_code ignored;
    fs::remove(own + "-lock", ignored);
  } else if (!run.report.ok()) {
    // Stopped (cancelled, a later batch failed) and DB appeared meanwhile:
    // the clips stored stay where they are, named (importing again into DB
    // would run under the same stop).
    throw CommandError{"import: " + run.report.status().ToString() + "; " + db +
                           " was created by another process meanwhile: the " + std::to_string(run.clips_after) +
                           " clips stored are in " + own + " (import its files into " + db + " again, then remove it)",
                       exit_code_for(run.report.status())};
  } else {
    remove_database_files(own);
    std::fprintf(stderr, "note: %s was created by another process during this import: importing into it\n",
                 db.c_str());
    run = import_into(db, files, opts);
  }
  return run;
}

void cmd_import(const ImportArgs& a) {
  auto files = expand_inputs(a.inputs);
  if (files.empty()) throw CommandError{"no .bvh or .amc files in the given inputs"};
  ImportOptions opts;
  opts.tags.fixed = parse_tags(a.tags);
  for (const auto& [k, v] : opts.tags.fixed)
    if (v.empty()) throw CommandError{"--tag " + k + "=: an empty value (on a clip, tag " + k + "= removes the tag)", 2};
  if (!a.name_pattern.empty()) opts.tags.name_pattern = preset_pattern(a.name_pattern);
  if (!a.manifest.empty()) opts.tags.manifest = a.manifest;
  if (!a.asf.empty()) opts.asf = a.asf;
  if (!a.mapping.empty()) opts.mapping_file = a.mapping;
  opts.strict = a.strict;
  opts.jobs = a.jobs;
  opts.cancel = &interrupt_flag();
  std::error_code ec;  // set for not-found too; any other error: the open names it
  // A symbolic link (or a chain of them) to a file not there yet: that
  // file is the one created.
  std::string target = a.db;
  for (int hops = 0; hops < 40 && fs::symlink_status(target, ec).type() == fs::file_type::symlink &&
                     fs::status(target, ec).type() == fs::file_type::not_found;
       ++hops) {
    const fs::path to = fs::read_symlink(target, ec);
    if (ec) break;
    target = (to.is_absolute() ? to : fs::path(target).parent_path() / to).string();
  }
  const bool first = fs::symlink_status(target, ec).type() == fs::file_type::not_found;
  ImportRun run = first ? first_import(target, files, opts) : import_into(a.db, files, opts);
  const std::string unchanged = first && run.clips_after == 0 ? "no database file created" : "database unchanged";
  const ImportReport& r = run.partial;  // the report, or what was done before an error
  for (const auto& f : r.failures) std::fprintf(stderr, "%s: %s\n", a.strict ? "bad file" : "skipped", f.error.c_str());
  for (const auto& w : r.warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
  auto name_some = [](const std::vector<std::string>& names) {
    std::string out = names.front();
    if (names.size() > 1) out += " and " + std::to_string(names.size() - 1) + " more";
    return out;
  };
  if (const std::size_t n = r.without_manifest_row.size())
    std::fprintf(stderr, "warning: %zu of the files %s no manifest row (no manifest tags): %s\n", n,
                 n == 1 ? "has" : "have", name_some(r.without_manifest_row).c_str());
  if (const std::size_t n = r.unused_manifest_rows.size())
    std::fprintf(stderr, "warning: %zu manifest %s none of the files: %s\n", n, n == 1 ? "row names" : "rows name",
                 name_some(r.unused_manifest_rows).c_str());
  if (a.json_out) {
    json fails = json::array();
    for (const auto& f : r.failures) fails.push_back({{"file", f.file}, {"error", f.error}});
    json out{{"files", files.size()},       {"inserted", r.inserted.size()},
             {"inserted_ids", r.inserted},   {"duplicates", r.duplicates},
             {"failures", fails},            {"bytes", r.bytes_parsed},
             {"bytes_parsed", r.bytes_parsed}, {"seconds_parse", r.seconds_parse},
             {"seconds_total", r.seconds_total}, {"embedded", r.embedded},
             {"indexed", r.indexed},         {"not_written", r.not_written},
             {"without_manifest_row", r.without_manifest_row}, {"unused_manifest_rows", r.unused_manifest_rows},
             {"warnings", r.warnings}};
    out["error"] = run.report.ok() ? json(nullptr) : json(run.report.status().ToString());
    std::cout << out.dump(-1, ' ', false, kJsonReplace) << "\n";
  } else if (run.report.ok() || !r.inserted.empty()) {
    std::printf("imported %zu of %zu files (%zu duplicates, %zu failed), %.1f MB in %.2f s (%.1f MB/s parse)",
                r.inserted.size(), files.size(), r.duplicates.size(), r.failures.size(), r.bytes_parsed / 1e6,
                r.seconds_total, r.seconds_parse > 0 ? r.bytes_parsed / 1e6 / r.seconds_parse : 0.0);
    if (r.embedded) std::printf(", %zu embedded", r.embedded);
    if (r.indexed) std::printf(", %zu indexed", r.indexed);
    std::printf("\n");
  }
  if (!run.report.ok()) {
    const Status& s = run.report.status();
    std::string msg = "import: " + s.ToString();
    if (!r.inserted.empty())
      msg += " (ids " + std::to_string(r.inserted.front()) +
             (r.inserted.size() > 1 ? " .. " + std::to_string(r.inserted.back()) : "") + ")";
    else
      msg += "; " + unchanged;
    if (!r.not_written.empty())
      msg += "; " + std::to_string(r.not_written.size()) + " files not written (import them again), from " +
             r.not_written.front();
    throw CommandError{msg, exit_code_for(s)};
  }
  note_late_interrupt("import");
  if (!r.failures.empty() && a.strict) throw CommandError{"strict import failed; " + unchanged};
  // Not strict: bad files are skipped while good ones land (exit 0); when
  // none could be read there is nothing to show for the run.
  if (!r.failures.empty() && r.inserted.empty() && r.duplicates.empty())
    throw CommandError{"no file imported: all " + std::to_string(r.failures.size()) + " failed; " + unchanged};
}

struct BuildArgs {
  std::string db;
  BuildOptions opts;
  bool json_out = false;
  std::vector<std::string> model_options, index_options;  // given on the command line
};

std::string joined(const std::vector<std::string>& names) {
  std::string out;
  for (const auto& n : names) out += (out.empty() ? "" : ", ") + n;
  return out;
}

// What a build kept although options for a new model or index were given
// (stderr: --json's stdout stays one object).
void note_kept(const BuildArgs& a, const BuildReport& r) {
  if (r.attempts > 1)
    std::fprintf(stderr, "note: clips were imported or removed while building: built %u times, from the last snapshot\n",
                 r.attempts);
  if (!r.training_frames && !a.model_options.empty())
    std::fprintf(stderr, "note: %s apply to a new model (add --retrain); the kept model v%u is unchanged\n",
                 joined(a.model_options).c_str(), r.model_version);
  if (!r.index_version && !a.opts.skip_index && !a.index_options.empty())
    std::fprintf(stderr, "note: %s apply to a new index (add --reindex); the kept index is unchanged\n",
                 joined(a.index_options).c_str());
  if (r.index_stale || r.index_damaged)
    std::fprintf(stderr,
                 "note: the index was rebuilt (%s) with this build's "
                 "index options: %s\n",
                 r.index_stale ? "clips embedded otherwise than when it was built" : "a record of it was damaged",
                 a.index_options.empty() ? "the defaults (give --references, --hub-neighbors, ... to keep others)"
                                         : joined(a.index_options).c_str());
}

void cmd_build(const BuildArgs& a) {
  Options o;
  o.create_if_missing = false;
  auto db = open_or_fail(a.db, o);
  BuildOptions opts = a.opts;
  opts.cancel = &interrupt_flag();
  auto r = take(db->build(opts), "build");
  note_late_interrupt("build");
  note_kept(a, r);
  if (a.json_out) {
    std::cout << json{{"model_version", r.model_version}, {"index_version", r.index_version},
                      {"training_frames", r.training_frames}, {"clips_embedded", r.clips_embedded},
                      {"references", r.references},        {"seconds_train", r.seconds_train},
                      {"seconds_embed", r.seconds_embed},  {"seconds_index", r.seconds_index},
                      {"seconds_hubs", r.seconds_hubs},    {"slack", r.slack}, {"erp_scale", r.erp_scale},
                      {"eigenvalues", r.eigenvalues},      {"discriminant_tag", r.discriminant_tag},
                      {"discriminant_dims", r.discriminant_dims},
                      {"discriminant_classes", r.discriminant_classes},
                      {"discriminant_clips", r.discriminant_clips}, {"index_stale", r.index_stale},
                      {"index_damaged", r.index_damaged}, {"attempts", r.attempts}}
                     .dump(-1, ' ', false, kJsonReplace)
              << "\n";
    return;
  }
  std::printf("model v%u: %zu training frames, train %.2f s; %zu clips embedded in %.2f s\n", r.model_version,
              r.training_frames, r.seconds_train, r.clips_embedded, r.seconds_embed);
  if (r.discriminant_dims)
    std::printf("  discriminant: %u dims from %u '%s' classes (%s)\n", r.discriminant_dims, r.discriminant_classes,
                r.discriminant_tag.c_str(),
                r.discriminant_clips ? (std::to_string(r.discriminant_clips) + " tagged clips").c_str() : "kept model");
  else if (r.training_frames && a.opts.discriminant_dims > 0 && !a.opts.discriminant_tag.empty() &&
           a.opts.discriminant_tag != "none")
    std::printf("  discriminant: none (fewer than 2 '%s' values with 2+ clips each: the model is unsupervised)\n",
                a.opts.discriminant_tag.c_str());
  const std::string& asked = a.opts.discriminant_tag;
  if (!r.training_frames && !asked.empty() && (asked == "none" ? r.discriminant_dims > 0 : asked != r.discriminant_tag))
    std::printf("  note: --discriminant-tag applies to a new model (add --retrain); the kept model's part: %s\n",
                r.discriminant_dims ? r.discriminant_tag.c_str() : "none");
  if (r.index_version)
    std::printf("index v%u: %zu references, slack %.4g, built in %.2f s (hub radii %.2f s)%s\n", r.index_version,
                r.references, r.slack, r.seconds_index, r.seconds_hubs,
                r.index_stale     ? "; rebuilt: clips embedded otherwise than when it was built"
                : r.index_damaged ? "; rebuilt: a record of the kept index was damaged"
                                  : "");
  if (r.erp_scale > 0)
    std::printf("distance: DTW + %g x %.4g x ERP (band %g)\n", a.opts.erp_weight, r.erp_scale, a.opts.band);
}


}  // namespace

void add_import_command(CLI::App& app) {
  auto a = std::make_shared<ImportArgs>();
  auto* c = app.add_subcommand("import", "Import .bvh / .amc files and folders (recursive)");
  c->add_option("db", a->db, "database file (created if missing)")->required();
  c->add_option("inputs", a->inputs, "files or folders")->required();
  c->add_option("--tag", a->tags, "key=value on every clip (repeatable)");
  c->add_option("--tags-from-name", a->name_pattern,
                "file-stem pattern with {field} placeholders, or a preset: bandai, cmu");
  c->add_option("--manifest", a->manifest, "CSV: file,key1,key2,... (file: a name, stem or path)");
  c->add_option("--asf", a->asf, "ASF skeleton for every .amc (default: longest-prefix .asf beside it)");
  c->add_option("--mapping", a->mapping, "JSON joint mapping canonical -> source name");
  c->add_flag("--strict", a->strict, "abort on the first bad file, database unchanged");
  c->add_option("-j,--jobs", a->jobs, "parsing threads (default: all cores)")->transform(whole_number(0, 256));
  c->add_flag("--json", a->json_out, "summary as JSON");
  c->callback([a] { cmd_import(*a); });
}

void add_build_command(CLI::App& app) {
  auto a = std::make_shared<BuildArgs>();
  auto& o = a->opts;
  auto* c = app.add_subcommand("build", "Train the embedding, embed all clips, build the reference index");
  c->add_option("db", a->db)->required();
  c->add_flag("--retrain", o.retrain, "new model version even if one exists");
  auto* reindex = c->add_flag("--reindex", o.reindex, "re-select references even if an index exists");
  auto* index_only = c->add_flag("--index-only", o.index_only, "keep the model; (re)build the index");
  auto* no_index = c->add_flag("--no-index", o.skip_index, "train and embed only");
  c->add_option("--method", o.method, "isomap | pca | raw")->check(CLI::IsMember({"isomap", "pca", "raw"}))->capture_default_str();
  c->add_option("--sample-frames", o.sample_frames, "Isomap training frames n")->transform(whole_number(2))->capture_default_str();
  c->add_option("--neighbors", o.neighbors, "Isomap k")->transform(whole_number(1, 100000))->capture_default_str();
  c->add_option("--dims", o.dims, "embedding dimension d")->transform(whole_number(1, 1024))->capture_default_str();
  c->add_option("--fps", o.fps, "feature frame rate")->check(number_in(0.001, 1000))->capture_default_str();
  c->add_option("--position-weight", o.position_weight)->check(non_negative_number())->capture_default_str();
  c->add_option("--angle-weight", o.angle_weight)->check(non_negative_number())->capture_default_str();
  c->add_option("--velocity-weight", o.velocity_weight)->check(non_negative_number())->capture_default_str();
  c->add_option("--idle-trim", o.idle_trim,
                "skip leading/trailing frames below this fraction of the clip's motion energy (0 = off)")
      ->check(number_in(0, 1))
      ->capture_default_str();
  c->add_option("--speed-normalize", o.speed_normalize,
                "divide each clip's pose velocities by their median norm (true | false)")
      ->capture_default_str();
  c->add_option("--yaw-smoothing", o.yaw_smoothing,
                "blend the root's yaw rate with its mean over +- this many seconds (0 = off)")
      ->check(number_in(0, 60))
      ->capture_default_str();
  c->add_option("--discriminant-tag", o.discriminant_tag,
                "tag key(s) whose values train the supervised part of the embedding, e.g. content or dataset,content "
                "(none = off)")
      ->capture_default_str();
  c->add_option("--discriminant-dims", o.discriminant_dims, "its dimensions (at most classes - 1; 0 = off)")
      ->transform(whole_number(0, 64))
      ->capture_default_str();
  c->add_option("--discriminant-weight", o.discriminant_weight, "its weight against the reduction's dimensions")
      ->capture_default_str();
  c->add_option("--discriminant-regularization", o.discriminant_regularization,
                "added to the within-class scatter, as a fraction of its mean variance")
      ->capture_default_str();
  c->add_option("--seed", o.seed)->transform(whole_number(0))->capture_default_str();
  c->add_option("--distance", o.distance, "dtw | erp | twed | euclidean")
      ->check(CLI::IsMember({"dtw", "erp", "twed", "euclidean"}))
      ->capture_default_str();
  c->add_option("--band", o.band, "DTW Sakoe-Chiba band (fraction of length)")->check(number_in(0, 1))->capture_default_str();
  c->add_option("--erp-weight", o.erp_weight,
                "DTW + this x scale x ERP in the same band (0 = plain DTW; the scale is measured with each index)")
      ->check(number_in(0, 1e6))
      ->capture_default_str();
  c->add_option("--references", o.references, "index references M")->transform(whole_number(1, 4096))->capture_default_str();
  c->add_option("--per-clip-refs", o.per_clip_refs, "references per clip m_s")->transform(whole_number(1, 4096))->capture_default_str();
  c->add_option("--omega", o.omega, "FAR/NEAR margin (<0: default)")->check(finite_number())->capture_default_str();
  c->add_option("--recall-target", o.recall_target, "DTW slack calibration target")->check(number_in(1e-9, 1))->capture_default_str();
  c->add_option("--hub-neighbors", o.hub_neighbors,
                "neighbours of each clip's hub radius, one index k-NN per clip (0 = no hub reduction; 10 turns it on)")
      ->transform(whole_number(0, 1000))
      ->capture_default_str();
  auto* hub_weight =
      c->add_option("--hub-weight", o.hub_weight, "the queries' default hub reduction weight (with --hub-neighbors > 0)")
          ->check(number_in(0, 1, true))
          ->capture_default_str();
  no_index->excludes(index_only)->excludes(reindex);
  c->add_flag("--json", a->json_out);
  c->callback([a, c, hub_weight] {
    if (hub_weight->count() > 0 && a->opts.hub_neighbors == 0)
      throw CommandError{"--hub-weight needs --hub-neighbors > 0 (the radii it weights; hub reduction is off by default)", 2};
    auto given = [c](std::initializer_list<const char*> names) {
      std::vector<std::string> out;
      for (const char* n : names)
        if (c->get_option(n)->count() > 0) out.emplace_back(n);
      return out;
    };
    a->model_options = given({"--method", "--sample-frames", "--neighbors", "--dims", "--fps", "--position-weight",
                              "--angle-weight", "--velocity-weight", "--idle-trim", "--speed-normalize",
                              "--yaw-smoothing"});
    a->index_options = given({"--references", "--per-clip-refs", "--omega", "--recall-target", "--hub-neighbors", "--hub-weight"});
    cmd_build(*a);
  });
}

}  // namespace mocapdb::cli
