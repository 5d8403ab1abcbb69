// ResizeGate: lets the map be resized while no transaction of this process
// is active (mdb_env_set_mapsize's rule, which LMDB does not check itself).
//
// Every transaction holds the gate shared for its lifetime; a resize waits
// until no thread holds it and runs exclusively. A pending resize blocks
// new holders (so a stream of readers cannot starve it), except threads
// that already hold the gate, which may enter again (no self-deadlock when
// a thread nests a read transaction).
//
// Thread-safety: all methods are thread-safe. enter/leave must be paired on
// one thread.
#pragma once

#include <condition_variable>
#include <functional>
#include <mutex>

#include "mocapdb/status.h"

namespace mocapdb::storage {

class ResizeGate {
 public:
  ResizeGate() = default;
  ResizeGate(const ResizeGate&) = delete;
  ResizeGate& operator=(const ResizeGate&) = delete;

  void enter_shared();
  void leave_shared();
  // True when the calling thread holds the gate shared at least once.
  bool held_by_this_thread() const;

  // Runs fn while no thread holds the gate. Returns FailedPrecondition
  // (without waiting) if the calling thread holds it itself, since that
  // would wait forever.
  Status exclusive(const std::function<Status()>& fn);

 private:
  int& this_thread_count() const;

  std::mutex mu_;
  std::condition_variable cv_;
  int holders_ = 0;       // shared holds, all threads
  int pending_ = 0;       // resizes waiting
  bool resizing_ = false;
};

}  // namespace mocapdb::storage
