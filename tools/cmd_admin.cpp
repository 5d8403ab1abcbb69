// init, ls, show, stats, export, dump, verify, rm, tag, compact, upgrade, salvage.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "cli.h"

namespace mocapdb::cli {
namespace {

struct AdminArgs {
  std::string db;
  bool json_out = false;
  std::vector<std::string> tags;
  std::vector<ClipId> ids;
  std::string out;
  std::string table;
  bool raw = false, stat = false;
  std::string key, value;
  bool no_model = false;
};

Options read_only_options() {
  Options o;
  o.create_if_missing = false;
  o.read_only = true;
  return o;
}

Options writable_existing() {
  Options o;
  o.create_if_missing = false;
  return o;
}

// Names, sources and tags are input bytes: invalid UTF-8 is replaced
// (U+FFFD) rather than thrown on, so --json output never aborts.
std::string text(const json& j, int indent = -1) { return j.dump(indent, ' ', false, json::error_handler_t::replace); }

void print_clip_line(const ClipInfo& c) {
  std::string tags;
  for (const auto& [k, v] : c.tags) tags += (tags.empty() ? "" : " ") + k + "=" + v;
  std::printf("%6llu  %-40s %6llu fr @%5.1f fps  %s\n", static_cast<unsigned long long>(c.id), c.name.c_str(),
              static_cast<unsigned long long>(c.frames), c.fps, tags.c_str());
}

void cmd_ls(const AdminArgs& a) {
  auto db = open_or_fail(a.db, read_only_options());
  std::vector<ClipId> damaged_records;
  auto clips = take(db->clips(parse_tags(a.tags), &damaged_records), "ls");
  std::size_t damaged = 0;
  const ClipInfo* first_damaged = nullptr;
  for (const auto& c : clips) {
    if (!c.embedding_problem.empty() && damaged++ == 0) first_damaged = &c;
    if (a.json_out)
      std::cout << text(to_json(c)) << "\n";
    else
      print_clip_line(c);
  }
  if (!a.json_out) std::printf("%zu clips\n", clips.size());
  // Listed from the clip records (the search state cannot load): a clip
  // whose embedding is damaged shows as not embedded; say so (the exit
  // code stays 0, as show's: verify is the check).
  if (damaged > 0)
    std::cerr << "ls: " << damaged << " clip(s) listed whose embedding record cannot be read, shown as not embedded (the "
              << "first: " << first_damaged->embedding_problem
              << ")\n  (`mocapdb build --retrain` re-embeds them; `mocapdb verify` lists every damaged record)\n";
  // Clip records that cannot be read at all: the others were listed.
  if (!damaged_records.empty()) {
    std::string ids;
    for (ClipId id : damaged_records) ids += (ids.empty() ? "" : ", ") + std::to_string(id);
    throw CommandError{"ls: " + std::to_string(damaged_records.size()) + " clip record" +
                           (damaged_records.size() == 1 ? "" : "s") + " damaged, not listed (id " + ids +
                           ")\n  (`mocapdb rm ID` removes such a clip, `mocapdb salvage` copies the others; "
                           "`mocapdb verify` lists every damaged record)",
                       3};
  }
}

struct MapArgs {
  std::vector<std::string> inputs;
  std::string asf, mapping;
  bool json_out = false;
};

// How each file would be imported: its mapping onto the canonical joints,
// height and length, or why it cannot be. Exit 1 when any file cannot.
void cmd_map(const MapArgs& a) {
  ImportOptions options;
  if (!a.asf.empty()) options.asf = a.asf;
  if (!a.mapping.empty()) options.mapping_file = a.mapping;
  std::size_t failed = 0;
  const auto files = expand_inputs(a.inputs);
  if (files.empty()) throw CommandError{"no .bvh or .amc files in the given inputs"};
  for (const auto& file : files) {
    json j;
    j["file"] = file.string();
    auto check = check_clip_file(file, options);
    if (!check.ok()) {
      // A mapping file that cannot be read fails the command once, not per file.
      if (!a.mapping.empty() && check.status().message().rfind(a.mapping + ":", 0) == 0)
        throw CommandError{check.status().message()};
      ++failed;
      j["error"] = check.status().message();
      if (a.json_out) std::cout << text(j, -1) << "\n";
      else std::cerr << "map: " << check.status().message() << "\n";
      continue;
    }
    const ClipInfo& c = check->info;
    j["convention"] = c.convention;
    j["height_m"] = c.height_m;
    j["fps"] = c.fps;
    j["frames"] = c.frames;
    j["joints"] = c.joints;
    json by_canonical = json::object();
    for (std::size_t i = 0; i < check->mapped_joints.size(); ++i)
      by_canonical[std::string(canonical_joint_name(i))] = check->mapped_joints[i];
    j["mapped_joints"] = by_canonical;
    if (a.json_out) {
      std::cout << text(j, -1) << "\n";
      continue;
    }
    std::printf("%s: %s, %.2f m, %llu frames at %.4g fps, %u joints\n ", file.string().c_str(), c.convention.c_str(),
                c.height_m, static_cast<unsigned long long>(c.frames), c.fps, c.joints);
    for (std::size_t i = 0; i < check->mapped_joints.size(); ++i)
      std::printf(" %s=%s", std::string(canonical_joint_name(i)).c_str(), check->mapped_joints[i].c_str());
    std::printf("\n");
  }
  if (failed) {
    throw CommandError{std::to_string(failed) + " file(s) cannot be imported (" +
                       (a.json_out ? "their \"error\" in the JSON lines)" : "reasons above)")};
  }
}

void cmd_show(const AdminArgs& a) {
  auto db = open_or_fail(a.db, read_only_options());
  std::size_t missing = 0;  // every id is shown that can be; the command fails after
  std::string first_error;
  for (ClipId id : a.ids) {
    auto got = db->clip(id);
    if (!got.ok()) {
      const std::string line = "show " + std::to_string(id) + ": " + got.status().ToString();
      if (missing++ == 0) first_error = line;
      if (a.ids.size() > 1) std::fprintf(stderr, "mocapdb: %s\n", line.c_str());
      continue;
    }
    const ClipInfo& c = *got;
    json j = to_json(c);
    // Which source joint became each canonical joint (absent for clips
    // imported before the map was stored). A clip verify would report is
    // still shown, with the reason its joints are not.
    auto joints = db->mapped_joints(id);
    if (!joints.ok()) {
      j["mapped_joints_error"] = joints.status().ToString();
      std::cerr << "show " << id << ": " << joints.status().ToString() << "\n";
    } else if (!joints->empty()) {
      json by_canonical = json::object();
      for (std::size_t i = 0; i < joints->size(); ++i)
        by_canonical[std::string(canonical_joint_name(i))] = (*joints)[i];
      j["mapped_joints"] = by_canonical;
    }
    std::cout << text(j, a.json_out ? -1 : 2) << "\n";
    if (!c.embedding_problem.empty())
      std::cerr << "show " << id << ": its embedding record cannot be read (" << c.embedding_problem
                << "): shown as not embedded (`mocapdb build --retrain` re-embeds it)\n";
  }
  if (missing == 1 && a.ids.size() == 1) throw CommandError{first_error};
  if (missing) throw CommandError{std::to_string(missing) + " of " + std::to_string(a.ids.size()) + " ids not shown"};
}

void cmd_stats(const AdminArgs& a) {
  auto db = open_or_fail(a.db, read_only_options());
  auto s = take(db->stats(), "stats");
  json j;
  j["format"] = s.format;
  j["clips"] = s.clips;
  j["frames"] = s.frames;
  j["seconds_of_motion"] = s.seconds_of_motion;
  j["generation"] = s.generation;
  j["model_version"] = s.model_version;
  j["index_version"] = s.index_version;
  j["clips_since_index"] = s.clips_since_index;
  j["distance"] = s.distance;
  j["erp_weight"] = s.erp_weight;
  j["erp_scale"] = s.erp_scale;
  j["file_bytes"] = s.file_bytes;
  j["map_bytes"] = s.map_bytes;
  j["residual"] = {{"p50", s.residual_p50}, {"p95", s.residual_p95}, {"max", s.residual_max}};
  j["drift_advice"] = s.drift_advice;
  j["index"] = {{"references", s.references}, {"mean_far", s.mean_far_size}, {"mean_near", s.mean_near_size},
                {"slack", s.index_slack},
                {"query_frames", {s.index_query_frames_lo, s.index_query_frames_hi}},
                {"hub_neighbors", s.hub_neighbors},
                {"hub_weight", s.hub_weight},
                {"clips_without_hub_radius", s.clips_without_hub_radius}};
  json tables = json::array();
  for (const auto& t : s.tables)
    tables.push_back({{"table", t.name}, {"entries", t.entries}, {"depth", t.depth},
                      {"branch_pages", t.branch_pages}, {"leaf_pages", t.leaf_pages},
                      {"overflow_pages", t.overflow_pages}, {"bytes", t.bytes}});
  j["tables"] = tables;
  j["tags"] = s.tag_counts;
  j["search_state_problem"] = s.search_state_problem;
  j["damaged_clip_records"] = s.damaged_clip_records;
  // A damaged embedding or index record: the counts still print (from the
  // clip records), the problem goes to stderr and the exit status is 3.
  const auto warn_damage = [&] {
    if (s.search_state_problem.empty()) return;
    std::string records;
    for (ClipId id : s.damaged_clip_records) records += (records.empty() ? "" : ", ") + std::to_string(id);
    if (!records.empty())
      throw CommandError{"the search state cannot load: " + s.search_state_problem + "\n  (" +
                             std::to_string(s.damaged_clip_records.size()) + " clip record" +
                             (s.damaged_clip_records.size() == 1 ? "" : "s") + " damaged, id " + records +
                             ": counted, their frames and tags not; `mocapdb rm ID` removes such a clip, "
                             "`mocapdb salvage` copies the others; `mocapdb verify` lists every damaged record)",
                         3};
    throw CommandError{"the search state cannot load: " + s.search_state_problem +
                           "\n  (counts from the clip records alone; queries fail until `mocapdb salvage` or "
                           "`mocapdb build --retrain` mends it; `mocapdb verify` lists every damaged record)",
                       3};
  };
  if (a.json_out) {
    std::cout << text(j) << "\n" << std::flush;
    warn_damage();
    return;
  }
  std::printf("clips %llu, frames %llu, %.1f s of motion, file %.1f MiB (map %.1f MiB), generation %llu, format %u%s\n",
              static_cast<unsigned long long>(s.clips), static_cast<unsigned long long>(s.frames),
              s.seconds_of_motion, s.file_bytes / 1048576.0, s.map_bytes / 1048576.0,
              static_cast<unsigned long long>(s.generation), s.format,
              s.format >= 3 ? " (sealed records)" : " (records without seals: `mocapdb upgrade`)");
  std::printf("model v%u, index v%u (%u references, mean FAR %.1f, NEAR %.1f, slack %.4g), %llu clips since index, "
              "distance %s\n",
              s.model_version, s.index_version, s.references, s.mean_far_size, s.mean_near_size, s.index_slack,
              static_cast<unsigned long long>(s.clips_since_index),
              distance_label(s).c_str());
  if (s.index_version && s.distance == "dtw")
    std::printf("index answers queries of %u-%u frames (at the model's rate; others: the exact scan)\n",
                s.index_query_frames_lo, s.index_query_frames_hi);
  if (s.hub_neighbors > 0)
    std::printf("hub reduction: weight %g, radii from %u neighbours, %llu clips on the median radius (added since)\n",
                s.hub_weight, s.hub_neighbors, static_cast<unsigned long long>(s.clips_without_hub_radius));
  std::printf("extension residual p50 %.3f, p95 %.3f, max %.3f%s%s\n", s.residual_p50, s.residual_p95,
              s.residual_max, s.drift_advice.empty() ? "" : " — ", s.drift_advice.c_str());
  std::printf("%-12s %10s %6s %8s %8s %9s %12s\n", "table", "entries", "depth", "branch", "leaf", "overflow",
              "bytes");
  for (const auto& t : s.tables)
    std::printf("%-12s %10llu %6llu %8llu %8llu %9llu %12llu\n", t.name.c_str(),
                static_cast<unsigned long long>(t.entries), static_cast<unsigned long long>(t.depth),
                static_cast<unsigned long long>(t.branch_pages), static_cast<unsigned long long>(t.leaf_pages),
                static_cast<unsigned long long>(t.overflow_pages), static_cast<unsigned long long>(t.bytes));
  for (const auto& [key, values] : s.tag_counts) {
    std::printf("tag %s:", key.c_str());
    int shown = 0;
    for (const auto& [v, n] : values) {
      if (++shown > 40) {
        std::printf(" …");
        break;
      }
      std::printf(" %s(%llu)", v.c_str(), static_cast<unsigned long long>(n));
    }
    std::printf("\n");
  }
  std::fflush(stdout);
  warn_damage();
}

void cmd_export(const AdminArgs& a) {
  auto db = open_or_fail(a.db, read_only_options());
  if (a.ids.size() != 1) throw CommandError{"export takes exactly one clip id", 2};
  std::string text = take(db->export_bvh(a.ids[0]), "export " + std::to_string(a.ids[0]));
  if (a.out.empty() || a.out == "-") {
    std::fwrite(text.data(), 1, text.size(), stdout);
    return;
  }
  // Written exactly where the user said: the clip's name never forms the path.
  std::ofstream f(a.out, std::ios::binary | std::ios::trunc);
  if (!f) throw CommandError{a.out + ": cannot write"};
  f.write(text.data(), static_cast<std::streamsize>(text.size()));
  if (!f) throw CommandError{a.out + ": write failed"};
}

void cmd_dump(const AdminArgs& a) {
  auto db = open_or_fail(a.db, read_only_options());
  if (a.stat) {  // mdb_stat-style sizes and counts, one JSON line per table
    auto s = take(db->stats(), "dump --stat");
    for (const auto& t : s.tables)
      if (a.table.empty() || a.table == t.name)
        std::cout << json{{"table", t.name}, {"entries", t.entries}, {"depth", t.depth},
                          {"branch_pages", t.branch_pages}, {"leaf_pages", t.leaf_pages},
                          {"overflow_pages", t.overflow_pages}, {"bytes", t.bytes}}
                         .dump(-1, ' ', false, kJsonReplace)
                  << "\n";
    std::cout << json{{"file_bytes", s.file_bytes}, {"map_bytes", s.map_bytes}}.dump(-1, ' ', false, kJsonReplace) << "\n";
    return;
  }
  DumpOptions opts;
  opts.table = a.table;
  opts.raw = a.raw;
  check(db->dump(opts, [](std::string_view line) { std::cout << line << "\n"; }), "dump");
}

void cmd_verify(const AdminArgs& a) {
  auto opened = Database::open(a.db, read_only_options());
  if (!opened.ok() && opened.status().IsCorruption()) {
    // Damage that stops the open (a meta page, the tables' catalog) is a finding, as any other.
    const std::string problem = opened.status().message();
    if (a.json_out)
      std::cout << text(json{{"records_checked", 0}, {"problems", json::array({problem})}, {"ok", false},
                             {"format", 0}, {"unsealed_records", 0}})
                << "\n";
    else  // salvage reads another snapshot, or a cut file's intact pages
      std::printf("problem: %s\nFAILED: the file cannot be opened; `mocapdb salvage %s COPY` reads what it can of it into a new file\n",
                  problem.c_str(), a.db.c_str());
    throw CommandError{"1 problem found", 3};
  }
  if (!opened.ok()) throw CommandError{a.db + ": " + opened.status().ToString()};
  auto db = std::move(opened).value();
  auto r = take(db->verify(), "verify");
  if (a.json_out) {
    std::cout << text(json{{"records_checked", r.records_checked}, {"problems", r.problems}, {"ok", r.ok()},
                           {"format", r.format}, {"unsealed_records", r.unsealed_records}})
              << "\n";
  } else {
    for (const auto& p : r.problems) std::printf("problem: %s\n", p.c_str());
    std::printf("%s: %llu records checked, %zu problems\n", r.ok() ? "ok" : "FAILED",
                static_cast<unsigned long long>(r.records_checked), r.problems.size());
    if (r.unsealed_records > 0)
      std::printf("format %u: %llu records without a seal (written by older builds); `mocapdb upgrade` seals them\n",
                  r.format, static_cast<unsigned long long>(r.unsealed_records));
  }
  if (!r.ok())
    throw CommandError{std::to_string(r.problems.size()) + (r.problems.size() == 1 ? " problem" : " problems") + " found",
                       3};
}

void cmd_compact(const AdminArgs& a) {
  auto db = open_or_fail(a.db, read_only_options());
  check(db->copy_compacted(a.out), "compact");
  std::error_code e1, e2;
  const auto before = std::filesystem::file_size(a.db, e1), after = std::filesystem::file_size(a.out, e2);
  if (a.json_out)
    std::cout << text(json{{"source", a.db}, {"copy", a.out}, {"source_bytes", e1 ? 0 : before},
                           {"copy_bytes", e2 ? 0 : after}})
              << "\n";
  else if (!e1 && !e2)
    std::printf("compacted copy %s: %.1f MB (source %.1f MB)\n", a.out.c_str(), after / 1e6, before / 1e6);
}

// Exit 3 (as verify) when a clip was lost or a record is damaged; the copy
// is written either way.
void cmd_salvage(const AdminArgs& a) {
  SalvageOptions options;
  options.keep_model = !a.no_model;
  auto r = take(salvage_database(a.db, a.out, options), "salvage");
  if (a.json_out) {
    json lost = json::array();
    for (const auto& l : r.lost) lost.push_back(json{{"id", l.id}, {"name", l.name}, {"problem", l.problem}});
    std::cout << text(json{{"source", a.db}, {"copy", a.out}, {"source_format", r.source_format},
                           {"clips_found", r.clips_found}, {"clips_salvaged", r.clips_salvaged},
                           {"features_recomputed", r.features_recomputed}, {"embeddings_reused", r.embeddings_reused},
                           {"model_version", r.model_version}, {"lost", lost}, {"problems", r.problems},
                           {"meta_damage", r.meta_damage}, {"meta_page_used", r.meta_page_used},
                           {"snapshot_txnid", r.snapshot_txnid}, {"open_damage", r.open_damage},
                           {"bytes_missing", r.bytes_missing}, {"seconds", r.seconds}})
              << "\n";
  } else {
    for (const auto& p : r.problems) std::printf("problem: %s\n", p.c_str());
    for (const auto& l : r.lost)
      std::printf("lost: clip %llu%s%s%s: %s\n", static_cast<unsigned long long>(l.id), l.name.empty() ? "" : " (",
                  l.name.c_str(), l.name.empty() ? "" : ")", l.problem.c_str());
    std::printf("salvaged %llu of %llu clips into %s in %.2f s", static_cast<unsigned long long>(r.clips_salvaged),
                static_cast<unsigned long long>(r.clips_found), a.out.c_str(), r.seconds);
    if (r.model_version != 0)
      std::printf("; model v%u kept (%llu embeddings reused)", r.model_version,
                  static_cast<unsigned long long>(r.embeddings_reused));
    if (r.features_recomputed != 0)
      std::printf("; features recomputed for %llu", static_cast<unsigned long long>(r.features_recomputed));
    std::printf("\nno index in the copy: `mocapdb build %s` %s\n", a.out.c_str(),
                r.model_version != 0 ? "adds it (queries meanwhile use the exact scan)" : "trains a model and adds it");
  }
  if (!r.lost.empty() || !r.problems.empty())
    throw CommandError{std::to_string(r.lost.size()) + (r.lost.size() == 1 ? " clip" : " clips") + " lost, " +
                           std::to_string(r.problems.size()) +
                           (r.problems.size() == 1 ? " other problem" : " other problems") + " (the copy holds the rest)",
                       3};
}

void cmd_upgrade(const AdminArgs& a) {
  auto db = open_or_fail(a.db, writable_existing());
  auto r = take(db->upgrade(UpgradeOptions{}), "upgrade");
  if (a.json_out)
    std::cout << text(json{{"format_before", r.format_before}, {"format_after", r.format_after},
                           {"records_sealed", r.records_sealed}, {"records_checked", r.records_checked},
                           {"transactions", r.transactions}, {"seconds", r.seconds}})
              << "\n";
  else
    std::printf("format %u -> %u: %llu of %llu records sealed in %.2f s\n", r.format_before, r.format_after,
                static_cast<unsigned long long>(r.records_sealed), static_cast<unsigned long long>(r.records_checked),
                r.seconds);
}

void cmd_rm(const AdminArgs& a) {
  auto db = open_or_fail(a.db, writable_existing());
  check(db->write([&](WriteBatch& b) {
    for (ClipId id : a.ids) MOCAPDB_RETURN_IF_ERROR(b.remove(id));
    return Status::OK();
  }),
        "rm");
  std::printf("removed %zu clips\n", a.ids.size());
}

void cmd_tag(const AdminArgs& a) {
  auto db = open_or_fail(a.db, writable_existing());
  auto tags = parse_tags(a.tags);
  check(db->write([&](WriteBatch& b) {
    for (ClipId id : a.ids)
      for (const auto& [k, v] : tags) MOCAPDB_RETURN_IF_ERROR(b.set_tag(id, k, v));
    return Status::OK();
  }),
        "tag");
}

}  // namespace

void add_admin_commands(CLI::App& app) {
  auto args = std::make_shared<AdminArgs>();
  auto* init = app.add_subcommand("init", "Create an empty database file");
  init->add_option("db", args->db, "database file")->required();
  init->callback([args] {
    std::error_code ec;
    // An empty file is initialised as a new one (LMDB's rule): "created".
    const bool existed = std::filesystem::exists(args->db, ec) && std::filesystem::file_size(args->db, ec) > 0 && !ec;
    Options o;
    auto db = open_or_fail(args->db, o);
    if (existed)
      std::printf("%s exists: a mocapdb database, kept as it is\n", args->db.c_str());
    else
      std::printf("created %s\n", args->db.c_str());
  });

  auto* ls = app.add_subcommand("ls", "List clips (optionally those with given tags)");
  ls->add_option("db", args->db)->required();
  ls->add_option("--tag", args->tags, "key=value filter (repeatable)");
  ls->add_flag("--json", args->json_out, "one JSON object per clip");
  ls->callback([args] { cmd_ls(*args); });

  auto* show = app.add_subcommand("show", "Show clips by id");
  show->add_option("db", args->db)->required();
  show->add_option("ids", args->ids)->required()->transform(whole_number(1));
  show->add_flag("--json", args->json_out);
  show->callback([args] { cmd_show(*args); });

  auto margs = std::make_shared<MapArgs>();
  auto* map = app.add_subcommand(
      "map", "How files would be imported, without a database: the joints mapped onto the canonical skeleton");
  map->add_option("files", margs->inputs, ".bvh / .amc files or folders")->required();
  map->add_option("--asf", margs->asf, "ASF skeleton for every AMC (default: found beside it)");
  map->add_option("--mapping", margs->mapping, "JSON mapping file to apply instead of the built-in rules");
  map->add_flag("--json", margs->json_out, "one JSON object per file; its mapped_joints is a mapping file");
  map->callback([margs] { cmd_map(*margs); });

  auto* stats = app.add_subcommand("stats", "Counts, sizes, model, index and drift");
  stats->add_option("db", args->db)->required();
  stats->add_flag("--json", args->json_out);
  stats->callback([args] { cmd_stats(*args); });

  auto* exp = app.add_subcommand("export", "Write a clip back as BVH");
  exp->add_option("db", args->db)->required();
  exp->add_option("id", args->ids)->required()->transform(whole_number(1));
  exp->add_option("-o,--output", args->out, "output file (default: stdout)");
  exp->callback([args] { cmd_export(*args); });

  auto* dump = app.add_subcommand("dump", "Every record as JSON lines");
  dump->add_option("db", args->db)->required();
  dump->add_option("--table", args->table, "only this table");
  dump->add_flag("--raw", args->raw, "hex bytes instead of decoded records");
  dump->add_flag("--stat", args->stat, "mdb_stat-style sizes and counts per table instead of records");
  // Accepted as every command's --json is; dump prints JSON lines either way.
  dump->add_flag("--json", args->json_out, "(the default: dump always prints JSON lines)");
  dump->callback([args] { cmd_dump(*args); });

  auto* verify = app.add_subcommand("verify", "Decode every record and check invariants (exit 3 on problems)");
  verify->add_option("db", args->db)->required();
  verify->add_flag("--json", args->json_out);
  verify->callback([args] { cmd_verify(*args); });

  auto* compact = app.add_subcommand(
      "compact", "Write a compacted copy without free pages (removed clips' space); the source is untouched");
  compact->add_option("db", args->db)->required();
  compact->add_option("copy", args->out, "new file to write (must not exist)")->required();
  compact->add_flag("--json", args->json_out);
  compact->callback([args] { cmd_compact(*args); });

  auto* salvage = app.add_subcommand(
      "salvage", "Write a new file from the intact clips of a damaged one (exit 3 when any were lost); the source is untouched");
  salvage->add_option("db", args->db)->required();
  salvage->add_option("copy", args->out, "new file to write (must not exist)")->required();
  salvage->add_flag("--no-model", args->no_model, "leave the model out (the copy's first build trains one)");
  salvage->add_flag("--json", args->json_out);
  salvage->callback([args] { cmd_salvage(*args); });

  auto* upgrade = app.add_subcommand(
      "upgrade", "Seal the records of a file written by older builds and mark it format 3 (older builds then refuse it)");
  upgrade->add_option("db", args->db)->required();
  upgrade->add_flag("--json", args->json_out);
  upgrade->callback([args] { cmd_upgrade(*args); });

  auto* rm = app.add_subcommand("rm", "Remove clips (one transaction)");
  rm->add_option("db", args->db)->required();
  rm->add_option("ids", args->ids)->required()->transform(whole_number(1));
  rm->callback([args] { cmd_rm(*args); });

  auto* tag = app.add_subcommand("tag", "Set tags on clips (empty value removes)");
  tag->add_option("db", args->db)->required();
  tag->add_option("ids", args->ids)->required()->transform(whole_number(1));
  tag->add_option("--tag", args->tags, "key=value")->required();
  tag->callback([args] { cmd_tag(*args); });
}

}  // namespace mocapdb::cli
