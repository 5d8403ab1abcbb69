// Fault-injection seam (LevelDB's Env idea): the Environment calls these
// hooks at the points where a disk or a full map can fail, so tests can make
// a commit fail, make the Nth put report a full map, or kill the process in
// the middle of a write, and then check that nothing half-written is visible.
//
// Thread-safety: hooks are called only from the thread that holds the
// (single) write transaction, so calls never overlap for one Environment;
// an injector shared by several Environments must synchronise itself
// (ScriptedFaults does, with atomics).
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>

#include "mocapdb/status.h"

namespace mocapdb::storage {

class FaultInjector {
 public:
  virtual ~FaultInjector() = default;
  // Before every put/del/del_dup/clear. A non-OK Status is returned by that
  // operation unchanged (the transaction stays usable; fn decides).
  virtual Status before_put(std::string_view /*table*/) { return Status::OK(); }
  // Before every put. true makes the put behave exactly like LMDB's
  // MDB_MAP_FULL: write() aborts, grows the map and reruns fn.
  virtual bool simulate_map_full(std::string_view /*table*/) { return false; }
  // After fn returned OK, just before mdb_txn_commit. Non-OK aborts the
  // transaction and write() returns it.
  virtual Status before_commit() { return Status::OK(); }
  // Just after a successful commit, before write() returns.
  virtual void after_commit() {}
};

// A FaultInjector driven by a small script, also read from the environment
// variable MOCAPDB_FAULT by Environment::open when EnvOptions::faults is null.
// Script: comma-separated key=N items (N >= 0), counted per process:
//   commit_fail_after=N   commits 1..N succeed, every later one fails with
//                         IOError "injected commit failure" (nothing written)
//   map_full_at_put=N     the Nth put (1-based) reports a full map, once
//   kill_before_commit=N  after N commits, the next commit SIGKILLs the
//                         process just before mdb_txn_commit
//   kill_after_commit=N   the Nth commit SIGKILLs the process just after
//                         mdb_txn_commit returned
// Example: MOCAPDB_FAULT=commit_fail_after=3
class ScriptedFaults : public FaultInjector {
 public:
  // InvalidArgument naming the bad item for anything else.
  static Result<std::unique_ptr<ScriptedFaults>> parse(std::string_view script);

  Status before_put(std::string_view table) override;
  bool simulate_map_full(std::string_view table) override;
  Status before_commit() override;
  void after_commit() override;

  uint64_t puts() const { return puts_.load(); }
  uint64_t commits() const { return commits_.load(); }

 private:
  static constexpr uint64_t kNever = UINT64_MAX;
  uint64_t commit_fail_after_ = kNever;
  uint64_t map_full_at_put_ = kNever;
  uint64_t kill_before_commit_ = kNever;
  uint64_t kill_after_commit_ = kNever;
  std::atomic<uint64_t> puts_{0};
  std::atomic<uint64_t> commits_{0};  // successful commits seen
};

}  // namespace mocapdb::storage
