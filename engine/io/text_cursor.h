// TextCursor: a forward-only view over a text file that tracks the 1-based
// line number, for the hand-written readers in this folder. It never
// allocates; tokens are views into the text and live as long as the text.
//
// Whitespace is space, tab, CR, VT and FF; '\n' ends a line (so CRLF and LF
// files read the same; the readers turn CR-only files into LF ones first,
// lone_cr_as_newline). Errors are formatted "<source>:<line>: <problem>".
//
// Thread-safety: a TextCursor belongs to one thread.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "mocapdb/status.h"

namespace mocapdb::io {

inline bool is_blank(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; }
inline bool is_space(char c) { return is_blank(c) || c == '\n'; }

enum class NumberError { kOk, kNotANumber, kNotFinite };

// Parses the whole of `token` as a finite double (optional leading '+' or
// '-', decimal or exponent form, ".5" accepted). Does not allocate.
NumberError parse_double(std::string_view token, double* out);

// Parses `p` up to `end` as a double followed by whitespace or `end`; on
// success stores the value, advances `*p` past it and returns kOk.
NumberError parse_double_prefix(const char** p, const char* end, double* out);

// "1e+09" style text of a bound, for messages.
std::string bound_text(double bound);

// Quotes `token` for an error message: at most 40 characters, bytes outside
// printable ASCII shown as \xHH, so binary garbage yields one clean line.
std::string quote_token(std::string_view token);

// For a text whose lines end in CR alone (classic Mac OS: a CR and no LF
// anywhere), a copy with each CR made a '\n' (the same length, so offsets
// and line numbers hold); empty for every other text, whose CRs stay
// blanks (so CRLF, "\r\r\n" and a stray CR in an LF file read as before).
std::optional<std::string> lone_cr_as_newline(std::string_view text);

// The text after a leading UTF-8 byte-order mark (editors on Windows save
// one), or the text itself; line numbers are unchanged.
inline std::string_view without_utf8_bom(std::string_view text) {
  return text.substr(0, 3) == "\xEF\xBB\xBF" ? text.substr(3) : text;
}

class TextCursor {
 public:
  TextCursor(std::string_view text, std::string_view source_name)
      : p_(text.data()), end_(text.data() + text.size()), source_(source_name) {}

  bool at_end() const { return p_ == end_; }
  std::uint64_t line() const { return line_; }
  std::string_view source() const { return source_; }
  std::size_t remaining() const { return static_cast<std::size_t>(end_ - p_); }
  const char* pos() const { return p_; }
  const char* end() const { return end_; }
  // REQUIRES: `p` lies in [pos(), end()] and the skipped bytes hold
  // `newlines` line breaks (the caller scanned them).
  void advance_to(const char* p, std::uint64_t newlines) { p_ = p; line_ += newlines; }

  // Skips blanks and line breaks (and, if `comment` is non-zero, everything
  // from `comment` to the end of its line).
  void skip_space(char comment = 0);
  // Skips blanks on the current line only.
  void skip_blanks();
  // After skip_blanks(): true at '\n' or the end of the text.
  bool at_line_end();
  // Consumes the rest of the current line including its '\n'.
  void skip_line();
  // The next whitespace-delimited token, possibly on a later line; empty at
  // the end of the text.
  std::string_view next_token(char comment = 0);
  // The next token on the current line; empty at the line end.
  std::string_view line_token();
  // The rest of the current line with blanks trimmed (not consumed: the
  // cursor stays at the '\n').
  std::string_view rest_of_line();

  Status error(std::string_view problem) const { return error_at(line_, problem); }
  Status error_at(std::uint64_t line, std::string_view problem) const;

 private:
  const char* p_;
  const char* end_;
  std::string_view source_;
  std::uint64_t line_ = 1;
};

// Formats "<source>:<line>: <problem>" as InvalidArgument.
Status input_error(std::string_view source, std::uint64_t line, std::string_view problem);

}  // namespace mocapdb::io
