#include "engine/io/text_cursor.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>

namespace mocapdb::io {

NumberError parse_double_prefix(const char** p, const char* end, double* out) {
  const char* s = *p;
  // from_chars rejects a leading '+', strtod (and some exporters) accept it.
  if (s != end && *s == '+' && s + 1 != end && s[1] != '-') ++s;
  double v = 0;
  auto [next, ec] = std::from_chars(s, end, v, std::chars_format::general);
  if (ec == std::errc::result_out_of_range) {
    // Too small for a double (1e-400) reads as 0, as strtod reads it; too
    // large is not finite. from_chars tells neither apart: strtod does.
    char text[64];
    const std::size_t n = static_cast<std::size_t>(next - s);
    if (n >= sizeof text) return NumberError::kNotFinite;
    std::memcpy(text, s, n);
    text[n] = '\0';
    if (!(std::fabs(std::strtod(text, nullptr)) < 1.0)) return NumberError::kNotFinite;
    v = 0;
    ec = std::errc();
  }
  if (ec != std::errc() || (next != end && !is_space(*next))) return NumberError::kNotANumber;
  if (!std::isfinite(v)) return NumberError::kNotFinite;
  *out = v;
  *p = next;
  return NumberError::kOk;
}

NumberError parse_double(std::string_view token, double* out) {
  if (token.empty()) return NumberError::kNotANumber;
  const char* p = token.data();
  const char* end = token.data() + token.size();
  NumberError e = parse_double_prefix(&p, end, out);
  if (e == NumberError::kOk && p != end) return NumberError::kNotANumber;
  return e;
}

std::string bound_text(double bound) {
  char text[32];
  std::snprintf(text, sizeof text, "%g", bound);
  return text;
}

std::string quote_token(std::string_view token) {
  static constexpr char kHex[] = "0123456789abcdef";
  constexpr std::size_t kMax = 40;
  std::string out = "'";
  for (std::size_t i = 0; i < token.size() && i < kMax; ++i) {
    auto c = static_cast<unsigned char>(token[i]);
    if (c >= 0x20 && c < 0x7f && c != '\'') {
      out += static_cast<char>(c);
    } else {
      out += "\\x";
      out += kHex[c >> 4];
      out += kHex[c & 15];
    }
  }
  if (token.size() > kMax) out += "...";
  out += '\'';
  return out;
}

std::optional<std::string> lone_cr_as_newline(std::string_view text) {
  // Only a file without a single LF: in LF and CRLF files (and one that
  // doubles its CRs, "\r\r\n") a CR stays a blank, as it always was.
  if (text.find('\r') == std::string_view::npos || text.find('\n') != std::string_view::npos) return std::nullopt;
  std::string out(text);
  for (char& c : out)
    if (c == '\r') c = '\n';
  return out;
}

Status input_error(std::string_view source, std::uint64_t line, std::string_view problem) {
  std::string msg(source);
  msg += ':';
  msg += std::to_string(line);
  msg += ": ";
  msg += problem;
  return Status::InvalidArgument(std::move(msg));
}

void TextCursor::skip_space(char comment) {
  while (p_ != end_) {
    char c = *p_;
    if (c == '\n') {
      ++line_;
    } else if (comment != 0 && c == comment) {
      while (p_ != end_ && *p_ != '\n') ++p_;
      continue;
    } else if (!is_blank(c)) {
      return;
    }
    ++p_;
  }
}

void TextCursor::skip_blanks() {
  while (p_ != end_ && is_blank(*p_)) ++p_;
}

bool TextCursor::at_line_end() {
  skip_blanks();
  return p_ == end_ || *p_ == '\n';
}

void TextCursor::skip_line() {
  while (p_ != end_ && *p_ != '\n') ++p_;
  if (p_ != end_) {
    ++p_;
    ++line_;
  }
}

std::string_view TextCursor::next_token(char comment) {
  skip_space(comment);
  return line_token();
}

std::string_view TextCursor::line_token() {
  skip_blanks();
  const char* start = p_;
  while (p_ != end_ && !is_space(*p_)) ++p_;
  return {start, static_cast<std::size_t>(p_ - start)};
}

std::string_view TextCursor::rest_of_line() {
  skip_blanks();
  const char* stop = p_;
  while (stop != end_ && *stop != '\n') ++stop;
  const char* last = stop;
  while (last != p_ && is_blank(last[-1])) --last;
  return {p_, static_cast<std::size_t>(last - p_)};
}

Status TextCursor::error_at(std::uint64_t line, std::string_view problem) const {
  return input_error(source_, line, problem);
}

}  // namespace mocapdb::io
