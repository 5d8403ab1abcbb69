#include <lmdb.h>

#include <algorithm>

#include "storage/keys.h"
#include "storage/lmdb_status.h"
#include "storage/txn.h"

namespace mocapdb::storage {

Cursor::Cursor(std::shared_ptr<detail::TxnState> state, MDB_cursor* cursor, Status status)
    : state_(std::move(state)), cursor_(cursor), status_(std::move(status)) {}

Cursor::Cursor(Cursor&& other) noexcept
    : state_(std::move(other.state_)),
      cursor_(std::exchange(other.cursor_, nullptr)),
      key_(other.key_),
      value_(other.value_),
      valid_(std::exchange(other.valid_, false)),
      status_(std::move(other.status_)),
      value_status_(std::move(other.value_status_)),
      value_sealed_(other.value_sealed_),
      seal_(other.seal_),
      table_name_(other.table_name_) {}

Cursor& Cursor::operator=(Cursor&& other) noexcept {
  if (this != &other) {
    close();
    state_ = std::move(other.state_);
    cursor_ = std::exchange(other.cursor_, nullptr);
    key_ = other.key_;
    value_ = other.value_;
    valid_ = std::exchange(other.valid_, false);
    status_ = std::move(other.status_);
    value_status_ = std::move(other.value_status_);
    value_sealed_ = other.value_sealed_;
    seal_ = other.seal_;
    table_name_ = other.table_name_;
  }
  return *this;
}

Cursor::~Cursor() { close(); }

void Cursor::close() {
  // After the transaction ended, LMDB's cursor is already closed (by us).
  if (cursor_ != nullptr && state_ && state_->txn != nullptr) {
    mdb_cursor_close(cursor_);
    std::erase(state_->cursors, cursor_);
  }
  cursor_ = nullptr;
  valid_ = false;
}

bool Cursor::move(int op, std::string_view key, std::string_view value) {
  valid_ = false;
  if (!status_.ok()) return false;
  if (cursor_ == nullptr || !state_ || state_->txn == nullptr) {
    status_ = Status::FailedPrecondition("cursor used after its transaction ended");
    return false;
  }
  MDB_val k{key.size(), const_cast<char*>(key.data())};
  MDB_val v{value.size(), const_cast<char*>(value.data())};
  int rc = mdb_cursor_get(cursor_, &k, &v, static_cast<MDB_cursor_op>(op));
  if (rc == MDB_NOTFOUND) return false;
  if (rc != 0) {
    status_ = lmdb_status(rc, "cursor");
    return false;
  }
  key_ = std::string_view(static_cast<const char*>(k.mv_data), k.mv_size);
  value_ = std::string_view(static_cast<const char*>(v.mv_data), v.mv_size);
  value_status_ = Status::OK();
  value_sealed_ = false;
  if (seal_ != SealMode::kNone) {
    auto u = unseal(key_, value_, seal_, table_name_);
    if (u.ok()) {
      value_ = u->payload;
      value_sealed_ = u->sealed;
    } else {
      value_status_ = u.status();
      value_ = {};
    }
  }
  valid_ = true;
  return true;
}

bool Cursor::first() { return move(MDB_FIRST); }
bool Cursor::last() { return move(MDB_LAST); }
bool Cursor::next() { return move(MDB_NEXT); }
bool Cursor::prev() { return move(MDB_PREV); }
bool Cursor::seek(std::string_view key) { return key.empty() ? first() : move(MDB_SET_RANGE, key); }
bool Cursor::seek_exact(std::string_view key) { return !key.empty() && move(MDB_SET_KEY, key); }
bool Cursor::next_key() { return move(MDB_NEXT_NODUP); }
bool Cursor::first_dup() { return valid_ && move(MDB_FIRST_DUP); }
bool Cursor::next_dup() { return valid_ && move(MDB_NEXT_DUP); }
bool Cursor::seek_dup(std::string_view key, std::string_view value) {
  return !key.empty() && move(MDB_GET_BOTH_RANGE, key, value);
}

Result<uint64_t> Cursor::count_dups() const {
  if (!valid_) return Status::FailedPrecondition("count_dups on an unpositioned cursor");
  size_t n = 0;
  int rc = mdb_cursor_count(cursor_, &n);
  if (rc != 0) return lmdb_status(rc, "count duplicates");
  return uint64_t{n};
}

}  // namespace mocapdb::storage
