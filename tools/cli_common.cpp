#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstdio>

#include "cli.h"

namespace mocapdb::cli {

namespace {
// Lock-free atomics: safe to store from a signal handler, and read by any thread.
std::atomic<bool> g_interrupted{false};
std::atomic<int> g_signal{0};
std::atomic<bool> g_handled[2] = {false, false};  // SIGINT, SIGTERM: the handler is installed
constexpr int kHandledSignals[2] = {SIGINT, SIGTERM};
static_assert(std::atomic<bool>::is_always_lock_free && std::atomic<int>::is_always_lock_free);

extern "C" void on_interrupt(int signal) {
  g_signal.store(signal, std::memory_order_release);
  g_interrupted.store(true, std::memory_order_release);
  // The next SIGINT or SIGTERM, of either kind, ends the process.
  for (int i = 0; i < 2; ++i)
    if (g_handled[i].load(std::memory_order_relaxed)) ::signal(kHandledSignals[i], SIG_DFL);
}
}  // namespace

const std::atomic<bool>& interrupt_flag() {
  static const bool installed = [] {
    struct sigaction action {};
    action.sa_handler = on_interrupt;
    sigemptyset(&action.sa_mask);
    for (int signal : kHandledSignals) sigaddset(&action.sa_mask, signal);  // one handler at a time
    action.sa_flags = SA_RESTART;  // reads and writes in progress go on (the flag is polled)
    for (int i = 0; i < 2; ++i) {
      struct sigaction old {};
      // A signal the process was started ignoring (a background job of a
      // script ignores SIGINT, nohup SIGHUP) stays ignored.
      if (::sigaction(kHandledSignals[i], nullptr, &old) == 0 && old.sa_handler == SIG_IGN) continue;
      g_handled[i].store(true);
      ::sigaction(kHandledSignals[i], &action, nullptr);
    }
    return true;
  }();
  (void)installed;
  return g_interrupted;
}

int interrupted_exit_code() {
  const int signal = g_signal.load(std::memory_order_acquire);
  return 128 + (signal ? signal : SIGINT);
}

std::unique_ptr<Database> open_or_fail(const std::string& path, const Options& options) {
  auto db = Database::open(path, options);
  if (!db.ok()) throw CommandError{path + ": " + db.status().ToString()};
  return std::move(db).value();
}

void note_late_interrupt(const std::string& command) {
  if (!g_interrupted.load(std::memory_order_acquire)) return;
  const int signal = g_signal.load(std::memory_order_acquire);
  std::fprintf(stderr, "note: %s arrived during %s's last write, which it does not stop: %s completed\n",
               signal == SIGTERM ? "SIGTERM" : "SIGINT", command.c_str(), command.c_str());
}

int exit_code_for(const Status& s) { return s.code() == Status::Code::kCancelled ? interrupted_exit_code() : 1; }

void check(const Status& s, const std::string& what) {
  if (!s.ok()) throw CommandError{what + ": " + s.ToString(), exit_code_for(s)};
}

std::string distance_label(const DatabaseStats& s) {
  if (s.distance != "dtw" || !(s.erp_weight > 0 && s.erp_scale > 0)) return s.distance;
  char buf[96];
  std::snprintf(buf, sizeof buf, "dtw + %.4g x %.4g x ERP (the same band)", s.erp_weight, s.erp_scale);
  return buf;
}

CLI::Validator whole_number(unsigned long long least, unsigned long long most) {
  return CLI::Validator(
      [least, most](std::string& text) {
        unsigned long long value = 0;
        const bool digits = !text.empty() && text.find_first_not_of("0123456789") == std::string::npos;
        // from_chars refuses what overflows 64 bits (a seed may use all 20 digits).
        const bool fits =
            digits && std::from_chars(text.data(), text.data() + text.size(), value).ec == std::errc();
        if (fits && value >= least && value <= most) {
          // Canonical decimal: CLI11 converts with base 0, so "010" would be
          // octal 8 (rm 010 removed clip 8) and "08" refused.
          text = std::to_string(value);
          return std::string();
        }
        return most == ULLONG_MAX
                   ? "a whole number of at least " + std::to_string(least) + " expected, got " + text
                   : "a whole number in [" + std::to_string(least) + ", " + std::to_string(most) + "] expected, got " + text;
      },
      most == ULLONG_MAX ? "N >= " + std::to_string(least)
                         : "N in [" + std::to_string(least) + ", " + std::to_string(most) + "]");
}

CLI::Validator number_in(double low, double high, bool high_open) {
  return CLI::Validator(
      [=](std::string& text) {
        double x = 0;
        if (CLI::detail::lexical_cast(text, x) && std::isfinite(x) && x >= low && (high_open ? x < high : x <= high))
          return std::string();
        char buf[96];
        std::snprintf(buf, sizeof buf, "a number in [%g, %g%s expected, got ", low, high, high_open ? ")" : "]");
        return buf + text;
      },
      "X");
}

CLI::Validator finite_number() {
  return CLI::Validator(
      [](std::string& text) {
        double x = 0;
        if (CLI::detail::lexical_cast(text, x) && std::isfinite(x)) return std::string();
        return "a finite number expected, got " + text;
      },
      "X");
}

CLI::Validator non_negative_number() {
  return CLI::Validator(
      [](std::string& text) {
        double x = -1;
        if (CLI::detail::lexical_cast(text, x) && std::isfinite(x) && x >= 0) return std::string();
        return "a finite number >= 0 expected, got " + text;
      },
      "X");
}

std::string preset_pattern(const std::string& name) {
  if (name == "bandai") return "dataset-{dataset}_{content}_{style}_{id}";
  if (name == "cmu") return "{subject}_{take}";
  if (Status bad = check_name_pattern(name); !bad.ok()) throw CommandError{"--tags-from-name: " + bad.message(), 2};
  return name;
}

std::vector<std::filesystem::path> expand_inputs(const std::vector<std::string>& inputs) {
  namespace fs = std::filesystem;
  std::vector<fs::path> out;
  for (const auto& in : inputs) {
    std::error_code ec;
    if (fs::is_directory(in, ec)) {
      std::vector<fs::path> found;
      for (auto it = fs::recursive_directory_iterator(in, fs::directory_options::skip_permission_denied, ec);
           !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
        if (!it->is_regular_file()) continue;
        auto ext = it->path().extension().string();
        std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
        if (ext == ".bvh" || ext == ".amc") found.push_back(it->path());
      }
      if (ec) throw CommandError{in + ": " + ec.message()};
      std::sort(found.begin(), found.end());
      out.insert(out.end(), found.begin(), found.end());
    } else if (fs::exists(in, ec)) {
      out.emplace_back(in);
    } else {
      throw CommandError{in + ": no such file or folder"};
    }
  }
  return out;
}

std::vector<std::pair<std::string, std::string>> parse_tag_list(const std::vector<std::string>& tags) {
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto& t : tags) {
    auto eq = t.find('=');
    if (eq == std::string::npos || eq == 0) throw CommandError{"tag '" + t + "': expected key=value", 2};
    if (Status bad = check_tag(t.substr(0, eq), t.substr(eq + 1)); !bad.ok()) throw CommandError{bad.message(), 2};
    out.emplace_back(t.substr(0, eq), t.substr(eq + 1));
  }
  return out;
}

std::map<std::string, std::string> parse_tags(const std::vector<std::string>& tags) {
  std::map<std::string, std::string> out;
  for (auto& [k, v] : parse_tag_list(tags))
    if (!out.emplace(k, v).second)  // a clip has one value per key: two would match nothing, or be dropped
      throw CommandError{"tag key '" + k + "' given twice ('" + out[k] + "' and '" + v + "'): one value per key", 2};
  return out;
}

json to_json(const ClipInfo& c) {
  json j;
  j["id"] = c.id;
  j["name"] = c.name;
  j["source"] = c.source;
  j["format"] = c.format;
  j["fps"] = c.fps;
  j["frames"] = c.frames;
  j["joints"] = c.joints;
  j["convention"] = c.convention;
  j["height_m"] = c.height_m;
  j["checksum"] = c.checksum;
  j["tags"] = c.tags;
  j["model_version"] = c.model_version;
  j["embedded_frames"] = c.embedded_frames;
  // Where the embedded (idle-trimmed) range starts, frames at the model's
  // rate; null when the embedding predates it.
  j["trim_begin"] = c.trim_begin == kUnknownTrimBegin ? json(nullptr) : json(c.trim_begin);
  j["residual"] = c.residual_mean;
  if (!c.embedding_problem.empty()) j["embedding_problem"] = c.embedding_problem;  // only when listed from a damaged state
  return j;
}

json to_json(const Hit& h) {
  json j{{"id", h.id},         {"name", h.name},   {"distance", h.distance}, {"score", h.score},
         {"decided_by", h.decided_by}, {"tags", h.tags}};
  if (h.match_begin_seconds >= 0)  // subsequence queries
    j["match"] = {{"begin_seconds", h.match_begin_seconds},
                  {"end_seconds", h.match_end_seconds},
                  {"offset_known", h.match_offset_known}};
  return j;
}

json to_json(const QueryStats& s) {
  return json{{"path", s.path},
              {"clips", s.clips},
              {"reference_distances", s.reference_distances},
              {"dropped_by_sets", s.dropped_by_sets},
              {"dropped_by_lower_bound", s.dropped_by_lower_bound},
              {"accepted_by_upper_bound", s.accepted_by_upper_bound},
              {"distances_computed", s.distances_computed},
              {"distances_abandoned", s.distances_abandoned},
              {"seconds_load", s.seconds_load},
              {"seconds_embed", s.seconds_embed},
              {"seconds_search", s.seconds_search},
              {"seconds_total", s.seconds_total},
              {"residual", s.residual},
              {"query_frames", s.query_frames},
              {"query_from_seconds", s.query_from_seconds},
              {"query_to_seconds", s.query_to_seconds},
              {"hub_weight", s.hub_weight},
              {"references_missed", s.references_missed},
              {"answer_slack_needed", s.answer_slack_needed},
              {"answers_short", s.answers_short},
              {"fallback", s.fallback}};
}

json to_json(const EvalClassScores& s) {
  return json{{"queries", s.queries},
              {"precision_at_1", s.precision_at_1},
              {"precision_at_k", s.precision_at_k},
              {"r_precision", s.r_precision},
              {"map", s.mean_average_precision},
              {"recall_at_k", s.recall_at_k},
              {"range_precision", s.range_precision},
              {"range_recall", s.range_recall}};
}

Progress::Progress(std::string label) : label_(std::move(label)), enabled_(isatty(STDERR_FILENO) != 0) {}

void Progress::update(std::size_t done, std::size_t total) {
  if (!enabled_ || total == 0) return;
  std::size_t percent = done * 100 / total;
  if (percent == last_percent_) return;
  last_percent_ = percent;
  int bar = static_cast<int>(percent / 4);
  std::fprintf(stderr, "\r%s [%-25.*s] %3zu%% %zu/%zu", label_.c_str(), bar, "#########################",
               percent, done, total);
  std::fflush(stderr);
}

void Progress::finish() {
  if (enabled_ && last_percent_ != 101) std::fprintf(stderr, "\n");
}

}  // namespace mocapdb::cli
