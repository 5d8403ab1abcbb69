#include "storage/resize_gate.h"

#include <utility>
#include <vector>

namespace mocapdb::storage {

namespace {

// Per thread: how many times it holds each gate. Tiny (one entry per open
// Environment the thread touches), so a vector beats a map.
thread_local std::vector<std::pair<const ResizeGate*, int>> tl_holds;

}  // namespace

int& ResizeGate::this_thread_count() const {
  for (auto& [gate, count] : tl_holds) {
    if (gate == this) return count;
  }
  tl_holds.emplace_back(this, 0);
  return tl_holds.back().second;
}

bool ResizeGate::held_by_this_thread() const {
  for (const auto& [gate, count] : tl_holds) {
    if (gate == this) return count > 0;
  }
  return false;
}

void ResizeGate::enter_shared() {
  int& mine = this_thread_count();
  std::unique_lock<std::mutex> lock(mu_);
  if (mine == 0) cv_.wait(lock, [&] { return !resizing_ && pending_ == 0; });
  ++holders_;
  ++mine;
}

void ResizeGate::leave_shared() {
  int& mine = this_thread_count();
  {
    std::lock_guard<std::mutex> lock(mu_);
    --holders_;
    --mine;
  }
  if (mine == 0) {
    std::erase_if(tl_holds, [this](const auto& e) { return e.first == this && e.second == 0; });
  }
  cv_.notify_all();
}

Status ResizeGate::exclusive(const std::function<Status()>& fn) {
  if (held_by_this_thread()) {
    return Status::FailedPrecondition(
        "the map must grow but this thread still holds a transaction; end it first");
  }
  {
    std::unique_lock<std::mutex> lock(mu_);
    ++pending_;
    cv_.wait(lock, [&] { return holders_ == 0 && !resizing_; });
    --pending_;
    resizing_ = true;
  }
  Status s = fn();
  {
    std::lock_guard<std::mutex> lock(mu_);
    resizing_ = false;
  }
  cv_.notify_all();
  return s;
}

}  // namespace mocapdb::storage
