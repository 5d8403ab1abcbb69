// Shared pieces of the mocapdb command-line tool. The tool uses the public
// API (mocapdb/...): it parses arguments, calls the library, prints; only
// the bench commands also reach into engine modules.
#pragma once

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <atomic>
#include <filesystem>
#include <memory>
#include <climits>
#include <string>
#include <vector>

#include "mocapdb/database.h"

namespace mocapdb::cli {

// Every JSON printed: names and tags come from input files, so invalid UTF-8
// is replaced (U+FFFD), never fatal: .dump(-1, ' ', false, kJsonReplace).
inline constexpr auto kJsonReplace = nlohmann::json::error_handler_t::replace;

using json = nlohmann::ordered_json;

// Thrown inside a command to end with one clear line and exit code `code`.
struct CommandError {
  std::string message;
  int code = 1;
};

// A flag set by the first SIGINT or SIGTERM once this was called (the
// handler is installed then, and only for commands that poll the flag, as
// ImportOptions/BuildOptions/EvalOptions::cancel); a second signal ends the
// process as before, and a signal the process was started ignoring stays
// ignored. interrupted_exit_code(): 128 + the signal's number
// (130 for SIGINT), the shell's code for a process the signal ended.
const std::atomic<bool>& interrupt_flag();
int interrupted_exit_code();
// After a command that polls the flag finished anyway (the signal came
// during its last write, which a cancel does not stop): a note on stderr
// that it was seen and the command completed.
void note_late_interrupt(const std::string& command);

// The exit code of a failed call: interrupted_exit_code() for Cancelled, else 1.
int exit_code_for(const Status& s);

// Opens the database or throws CommandError with the status text.
std::unique_ptr<Database> open_or_fail(const std::string& path, const Options& options);
// value or CommandError.
template <typename T>
T take(Result<T> r, const std::string& what) {
  if (!r.ok()) throw CommandError{what + ": " + r.status().ToString(), exit_code_for(r.status())};
  return std::move(r).value();
}
void check(const Status& s, const std::string& what);

// Files to import: plain files as given; folders walked recursively for
// .bvh and .amc files (sorted, so imports are deterministic).
std::vector<std::filesystem::path> expand_inputs(const std::vector<std::string>& inputs);
// A --tags-from-name value: a preset's pattern (bandai, cmu), else the pattern itself.
std::string preset_pattern(const std::string& name);

// The database's distance for one-line summaries: "dtw", or with DTW's ERP
// term "dtw + 0.5 x 0.1675 x ERP (the same band)".
std::string distance_label(const DatabaseStats& stats);

// Option checks (usage errors, exit 2): a whole number >= `least` written
// as digits only (CLI11 would otherwise read "-1" into an unsigned as its
// wrap-around); a finite number >= 0.
// A decimal whole number in [least, most], rewritten to canonical decimal:
// use with ->transform() (->check() runs on a copy, and CLI11 would read
// a leading 0 as octal).
CLI::Validator whole_number(unsigned long long least, unsigned long long most = ULLONG_MAX);
CLI::Validator non_negative_number();
// A finite number in [low, high] (or [low, high) when high_open).
CLI::Validator number_in(double low, double high, bool high_open = false);
CLI::Validator finite_number();

// "key=value" arguments (CommandError otherwise), in order, repeats kept
// (parse_tags refuses a repeated key instead, exit 2).
std::vector<std::pair<std::string, std::string>> parse_tag_list(const std::vector<std::string>& tags);
// The same into a map (CommandError on a malformed one; a repeated key keeps its last value).
std::map<std::string, std::string> parse_tags(const std::vector<std::string>& tags);

json to_json(const ClipInfo& c);
json to_json(const Hit& h);
json to_json(const QueryStats& s);
json to_json(const EvalClassScores& s);

// A progress line on stderr when it is a terminal; nothing otherwise.
class Progress {
 public:
  explicit Progress(std::string label);
  void update(std::size_t done, std::size_t total);
  void finish();

 private:
  std::string label_;
  bool enabled_;
  std::size_t last_percent_ = 101;
};

// Command registration, one function per command group.
void add_admin_commands(CLI::App& app);   // init, ls, show, stats, export, dump, verify, rm, tag, compact, upgrade, salvage
void add_import_command(CLI::App& app);
void add_build_command(CLI::App& app);
void add_query_commands(CLI::App& app);   // query, eval
void add_bench_commands(CLI::App& app);   // bench import|query|subsequence|augment
void add_bench_augment_command(CLI::App& bench);
// bench query's kernel section: DTW at the database's band on pairs of the
// given stored clips, ns per band cell for the kernel against the plain
// scalar full-matrix baseline, in the same run. Opens `db` read-only itself
// (the caller must have closed its Database: one LMDB environment per file
// and process).
void bench_dtw_kernel(const std::string& db, const std::vector<ClipId>& ids);
// bench subsequence's kernel section: subsequence DTW on pairs of the query
// clips against its plain full-matrix reference, ns per cell.
void bench_subsequence_kernel(const std::string& db, const std::vector<ClipId>& ids);

}  // namespace mocapdb::cli
