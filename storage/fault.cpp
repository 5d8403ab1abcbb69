#include "storage/fault.h"

#include <csignal>
#include <charconv>
#include <unistd.h>

namespace mocapdb::storage {

namespace {

[[noreturn]] void kill_self() {
  ::kill(::getpid(), SIGKILL);
  ::_exit(137);  // not reached
}

Status parse_item(std::string_view item, uint64_t& value) {
  uint64_t v = 0;
  auto [end, ec] = std::from_chars(item.data(), item.data() + item.size(), v);
  if (ec != std::errc() || end != item.data() + item.size() || item.empty()) {
    return Status::InvalidArgument("MOCAPDB_FAULT: '" + std::string(item) + "' is not a count");
  }
  value = v;
  return Status::OK();
}

}  // namespace

Result<std::unique_ptr<ScriptedFaults>> ScriptedFaults::parse(std::string_view script) {
  auto faults = std::make_unique<ScriptedFaults>();
  while (!script.empty()) {
    size_t comma = script.find(',');
    std::string_view item = script.substr(0, comma);
    script = comma == std::string_view::npos ? std::string_view() : script.substr(comma + 1);
    size_t eq = item.find('=');
    std::string_view key = item.substr(0, eq);
    std::string_view number = eq == std::string_view::npos ? std::string_view() : item.substr(eq + 1);
    uint64_t* target = nullptr;
    if (key == "commit_fail_after") target = &faults->commit_fail_after_;
    else if (key == "map_full_at_put") target = &faults->map_full_at_put_;
    else if (key == "kill_before_commit") target = &faults->kill_before_commit_;
    else if (key == "kill_after_commit") target = &faults->kill_after_commit_;
    if (target == nullptr || eq == std::string_view::npos) {
      return Status::InvalidArgument("MOCAPDB_FAULT: unknown item '" + std::string(item) +
                                     "' (expected commit_fail_after=N, map_full_at_put=N, "
                                     "kill_before_commit=N or kill_after_commit=N)");
    }
    MOCAPDB_RETURN_IF_ERROR(parse_item(number, *target));
  }
  return faults;
}

Status ScriptedFaults::before_put(std::string_view) { return Status::OK(); }

bool ScriptedFaults::simulate_map_full(std::string_view) {
  return puts_.fetch_add(1) + 1 == map_full_at_put_;
}

Status ScriptedFaults::before_commit() {
  uint64_t done = commits_.load();
  if (done >= kill_before_commit_) kill_self();
  if (done >= commit_fail_after_) return Status::IOError("injected commit failure (MOCAPDB_FAULT)");
  return Status::OK();
}

void ScriptedFaults::after_commit() {
  uint64_t done = commits_.fetch_add(1) + 1;
  if (done == kill_after_commit_) kill_self();
}

}  // namespace mocapdb::storage
