#include "storage/txn.h"

#include <lmdb.h>

#include <algorithm>

#include "storage/env.h"
#include "storage/keys.h"
#include "storage/lmdb_status.h"

namespace mocapdb::storage {

namespace {

MDB_val to_val(std::string_view s) { return MDB_val{s.size(), const_cast<char*>(s.data())}; }

unsigned int put_flags(PutFlags f) {
  switch (f) {
    case PutFlags::kOverwrite: return 0;
    case PutFlags::kNoOverwrite: return MDB_NOOVERWRITE;
    case PutFlags::kAppend: return MDB_APPEND;
    case PutFlags::kNoDupData: return MDB_NODUPDATA;
    case PutFlags::kAppendDup: return MDB_APPENDDUP;
  }
  return 0;
}

std::string where(std::string_view op, Table table, std::string_view key) {
  return std::string(op) + " " + describe_key(key) + " in table '" + std::string(table.name()) + "'";
}

}  // namespace

ReadTxn::ReadTxn(const Environment* env, std::shared_ptr<detail::TxnState> state)
    : env_(env), state_(std::move(state)) {}

ReadTxn::ReadTxn(ReadTxn&& other) noexcept : env_(other.env_), state_(std::move(other.state_)) {}

ReadTxn& ReadTxn::operator=(ReadTxn&& other) noexcept {
  if (this != &other) {
    end();
    env_ = other.env_;
    state_ = std::move(other.state_);
  }
  return *this;
}

ReadTxn::~ReadTxn() { end(); }

void ReadTxn::end() {
  if (state_ && state_->txn != nullptr) env_->end_txn(*state_);
}

Status ReadTxn::check_usable(Table table) const {
  if (!active()) return Status::FailedPrecondition("transaction has already ended");
  if (!table.valid()) return Status::InvalidArgument("invalid (default-constructed) table handle");
  if (table.owner_ != env_) {
    return Status::InvalidArgument("table '" + std::string(table.name()) + "' belongs to another database");
  }
  return Status::OK();
}

Status ReadTxn::check_readable(Table table) const {
  MOCAPDB_RETURN_IF_ERROR(check_usable(table));
  if (!table.checked()) return Status::OK();
  if (!state_->write) return env_->checked_pages(*this, table);
  std::vector<unsigned int>& done = state_->checked_dbis;
  if (std::find(done.begin(), done.end(), table.dbi()) != done.end()) return Status::OK();
  MOCAPDB_RETURN_IF_ERROR(env_->checked_pages(*this, table));
  done.push_back(table.dbi());
  return Status::OK();
}

Result<std::string_view> ReadTxn::get(Table table, std::string_view key) const {
  MOCAPDB_RETURN_IF_ERROR(check_readable(table));
  MDB_val k = to_val(key);
  MDB_val v;
  int rc = mdb_get(state_->txn, table.dbi(), &k, &v);
  if (rc != 0) return lmdb_status(rc, where("get", table, key));
  const std::string_view stored(static_cast<const char*>(v.mv_data), v.mv_size);
  if (table.seal() == SealMode::kNone) return stored;
  auto u = unseal(key, stored, table.seal(), table.name());
  if (!u.ok()) return u.status();
  return u->payload;
}

Result<uint64_t> ReadTxn::entries(Table table) const {
  MOCAPDB_RETURN_IF_ERROR(check_usable(table));
  MDB_stat st;
  int rc = mdb_stat(state_->txn, table.dbi(), &st);
  if (rc != 0) return lmdb_status(rc, "count entries of table '" + std::string(table.name()) + "'");
  return uint64_t{st.ms_entries};
}

uint64_t ReadTxn::snapshot_id() const { return active() ? mdb_txn_id(state_->txn) : 0; }

uint64_t ReadTxn::base_snapshot() const {
  const uint64_t id = snapshot_id();
  return state_ && state_->write && id > 0 ? id - 1 : id;
}

Cursor ReadTxn::cursor(Table table) const {
  Status s = check_readable(table);
  if (!s.ok()) return Cursor(nullptr, nullptr, s);
  MDB_cursor* c = nullptr;
  int rc = mdb_cursor_open(state_->txn, table.dbi(), &c);
  if (rc != 0) {
    return Cursor(nullptr, nullptr, lmdb_status(rc, "open a cursor on table '" + std::string(table.name()) + "'"));
  }
  state_->cursors.push_back(c);
  Cursor cursor(state_, c, Status::OK());
  cursor.seal_ = table.seal();
  cursor.table_name_ = table.name();
  return cursor;
}

Status WriteTxn::before_write(Table table, bool is_put) {
  if (map_full_) return Status::ResourceExhausted("map full; write() retries the transaction");
  MOCAPDB_RETURN_IF_ERROR(check_readable(table));
  FaultInjector* faults = env_->faults();
  if (faults == nullptr) return Status::OK();
  MOCAPDB_RETURN_IF_ERROR(faults->before_put(table.name()));
  if (is_put && faults->simulate_map_full(table.name())) {
    map_full_ = true;
    return Status::ResourceExhausted("map full (injected); write() retries the transaction");
  }
  return Status::OK();
}

Status WriteTxn::note(int rc, std::string_view what) {
  if (rc == MDB_MAP_FULL) map_full_ = true;
  if (rc == 0) state_->wrote = true;
  return lmdb_status(rc, what);
}

Status WriteTxn::put(Table table, std::string_view key, std::string_view value, PutFlags flags) {
  MOCAPDB_RETURN_IF_ERROR(before_write(table, true));
  if (flags == PutFlags::kOverwrite) MOCAPDB_RETURN_IF_ERROR(check_replaced_value(table, key));
  MDB_val k = to_val(key);
  MDB_val v = to_val(value);
  if (table.seal() != SealMode::kRequire) {  // kAccept writes what builds before seals read
    int rc = mdb_put(state_->txn, table.dbi(), &k, &v, put_flags(flags));
    return note(rc, rc == 0 ? std::string_view() : where("put", table, key));
  }
  // Sealed: LMDB reserves the value's space in its page and value and seal
  // are written there (no copy of the record on the heap). MDB_RESERVE is
  // not allowed for kDupSort tables, which are never sealed
  // (Table::with_seal). key and value must not point into the map (txn.h).
  v.mv_size = value.size() + kSealSize;
  v.mv_data = nullptr;
  int rc = mdb_put(state_->txn, table.dbi(), &k, &v, put_flags(flags) | MDB_RESERVE);
  if (rc == 0) write_sealed(key, value, static_cast<char*>(v.mv_data));
  return note(rc, rc == 0 ? std::string_view() : where("put", table, key));
}

Status WriteTxn::del(Table table, std::string_view key) {
  MOCAPDB_RETURN_IF_ERROR(before_write(table, false));
  MOCAPDB_RETURN_IF_ERROR(check_replaced_value(table, key));
  MDB_val k = to_val(key);
  int rc = mdb_del(state_->txn, table.dbi(), &k, nullptr);
  return note(rc, rc == 0 ? std::string_view() : where("delete", table, key));
}

Status WriteTxn::del_dup(Table table, std::string_view key, std::string_view value) {
  MOCAPDB_RETURN_IF_ERROR(before_write(table, false));
  MDB_val k = to_val(key);
  MDB_val v = to_val(value);
  int rc = mdb_del(state_->txn, table.dbi(), &k, &v);
  return note(rc, rc == 0 ? std::string_view() : where("delete a value of", table, key));
}

Status WriteTxn::clear(Table table) {
  MOCAPDB_RETURN_IF_ERROR(before_write(table, false));
  // mdb_drop frees every overflow run the table holds, by their headers.
  if (table.checked()) {
    PageCheck check;
    MOCAPDB_RETURN_IF_ERROR(check_pages(table.name(), /*overflow_headers=*/true, check));
    if (check.problems.empty()) MOCAPDB_RETURN_IF_ERROR(check_longer_runs(check.longer_runs, table.name(), check));
    if (!check.problems.empty()) return Status::Corruption(check.problems.front());
    if (!check.write_hazards.empty()) return Status::Corruption(check.write_hazards.front());
  }
  int rc = mdb_drop(state_->txn, table.dbi(), 0);
  return note(rc, rc == 0 ? std::string_view() : "clear table '" + std::string(table.name()) + "'");
}

}  // namespace mocapdb::storage
