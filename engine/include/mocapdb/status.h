// Errors are values: every fallible call in mocapdb returns a Status or a
// Result<T>. No exception of the engine's crosses the public API: a failed
// allocation in import, build, verify, eval or a query, on any of its
// threads, is ResourceExhausted. An exception thrown by the caller's own
// callback (write()'s fn, a progress or dump callback) reaches the caller,
// after the transaction it ran in was rolled back.
//
// Thread-safety: Status and Result are plain values; distinct objects may be
// used from distinct threads freely.
#pragma once

#include <cassert>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <variant>

namespace mocapdb {

class [[nodiscard]] Status {
 public:
  enum class Code : unsigned char {
    kOk = 0,
    kNotFound,         // a key, clip, model or file that does not exist
    kCorruption,       // stored bytes failed verification (checksum, FlatBuffers verifier, bounds)
    kInvalidArgument,  // bad input from the caller or a malformed input file
    kIOError,          // the operating system refused (errno text kept)
    kNotSupported,     // format version or feature this build cannot handle
    kAlreadyExists,    // e.g. re-importing a file with the same checksum
    kResourceExhausted,// disk full, map cannot grow, stated limit exceeded
    kBusy,             // the file is already open in this process (share one Database), or salvage's source is open
    kAborted,          // the caller's callback asked to roll back; a build whose inputs kept changing
    kFailedPrecondition, // e.g. querying before a model is built
    kCancelled,        // the caller's cancel flag was set (ImportOptions, BuildOptions, EvalOptions::cancel)
  };

  Status() = default;  // OK
  static Status OK() { return Status(); }
  static Status NotFound(std::string msg) { return {Code::kNotFound, std::move(msg)}; }
  static Status Corruption(std::string msg) { return {Code::kCorruption, std::move(msg)}; }
  static Status InvalidArgument(std::string msg) { return {Code::kInvalidArgument, std::move(msg)}; }
  static Status IOError(std::string msg) { return {Code::kIOError, std::move(msg)}; }
  static Status NotSupported(std::string msg) { return {Code::kNotSupported, std::move(msg)}; }
  static Status AlreadyExists(std::string msg) { return {Code::kAlreadyExists, std::move(msg)}; }
  static Status ResourceExhausted(std::string msg) { return {Code::kResourceExhausted, std::move(msg)}; }
  static Status Busy(std::string msg) { return {Code::kBusy, std::move(msg)}; }
  static Status Aborted(std::string msg) { return {Code::kAborted, std::move(msg)}; }
  static Status FailedPrecondition(std::string msg) { return {Code::kFailedPrecondition, std::move(msg)}; }
  static Status Cancelled(std::string msg) { return {Code::kCancelled, std::move(msg)}; }

  bool ok() const { return code_ == Code::kOk; }
  Code code() const { return code_; }
  const std::string& message() const { return message_; }
  bool IsNotFound() const { return code_ == Code::kNotFound; }
  bool IsCorruption() const { return code_ == Code::kCorruption; }
  bool IsInvalidArgument() const { return code_ == Code::kInvalidArgument; }

  // "Corruption: clips/42: checksum mismatch". "OK" for success.
  std::string ToString() const;
  static std::string_view CodeName(Code c);

  // Returns a copy whose message is "context: message" (no-op on OK).
  Status WithContext(std::string_view context) const;

 private:
  Status(Code c, std::string m) : code_(c), message_(std::move(m)) {}
  Code code_ = Code::kOk;
  std::string message_;
};

// Result<T>: a T, or the non-OK Status that explains why there is none.
template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : v_(std::move(value)) {}           // NOLINT: implicit by design
  Result(Status status) : v_(std::move(status)) {      // NOLINT
    assert(!std::get<Status>(v_).ok() && "Result built from an OK Status");
  }
  bool ok() const { return std::holds_alternative<T>(v_); }
  explicit operator bool() const { return ok(); }
  // REQUIRES: !ok() for status() to be non-OK; returns OK when a value is held.
  Status status() const { return ok() ? Status::OK() : std::get<Status>(v_); }
  // REQUIRES: ok().
  T& value() & { return std::get<T>(v_); }
  const T& value() const& { return std::get<T>(v_); }
  T&& value() && { return std::get<T>(std::move(v_)); }
  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }

 private:
  std::variant<T, Status> v_;
};

}  // namespace mocapdb

// Internal convenience; not part of the API contract. The local's name
// carries the line number so nested uses (a lambda inside the expression)
// do not shadow each other.
#define MOCAPDB_STATUS_CONCAT_INNER(a, b) a##b
#define MOCAPDB_STATUS_CONCAT(a, b) MOCAPDB_STATUS_CONCAT_INNER(a, b)
#define MOCAPDB_RETURN_IF_ERROR(expr)                                                   \
  do {                                                                                  \
    ::mocapdb::Status MOCAPDB_STATUS_CONCAT(mocapdb_status_, __LINE__) = (expr);        \
    if (!MOCAPDB_STATUS_CONCAT(mocapdb_status_, __LINE__).ok())                         \
      return MOCAPDB_STATUS_CONCAT(mocapdb_status_, __LINE__);                          \
  } while (0)
