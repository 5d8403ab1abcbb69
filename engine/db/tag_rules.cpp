#include "engine/db/tag_rules.h"

#include <fstream>
#include <sstream>

namespace mocapdb::db {
namespace {

bool valid_key(std::string_view key) {
  if (key.empty() || key.size() > 128) return false;
  for (char c : key) {
    bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
              c == '.' || c == '-';
    if (!ok) return false;
  }
  return true;
}

// Shortest-first match of fields[field..] against text[pos..]. The answer
// depends only on (field, pos), so failed pairs are remembered in `failed`
// ((fields + 1) x (text + 1) flags): without that a stem that does not match
// tries every split of the text into the fields, exponential in their number.
// With it: at most fields x positions calls, each scanning <= positions lengths.
bool match_from(const std::vector<std::string>& literals, const std::vector<std::string>& fields,
                std::string_view text, std::size_t field, std::size_t pos, std::vector<char>& failed,
                TagMap& out) {
  if (field == fields.size()) return pos == text.size();
  char& known_failure = failed[field * (text.size() + 1) + pos];
  if (known_failure) return false;
  const std::string& next_literal = literals[field + 1];
  bool last = field + 1 == fields.size();
  for (std::size_t len = 1; pos + len <= text.size(); ++len) {
    std::size_t after = pos + len;
    if (last && !next_literal.empty()) {
      // The final literal must end the text.
      if (text.size() - after != next_literal.size()) continue;
    }
    if (text.compare(after, next_literal.size(), next_literal) != 0) continue;
    if (match_from(literals, fields, text, field + 1, after + next_literal.size(), failed, out)) {
      out[fields[field]] = std::string(text.substr(pos, len));
      return true;
    }
  }
  known_failure = 1;
  return false;
}

}  // namespace

Result<NamePattern> NamePattern::compile(std::string_view pattern) {
  NamePattern p;
  std::string literal;
  for (std::size_t i = 0; i < pattern.size(); ++i) {
    char c = pattern[i];
    if (c == '}') return Status::InvalidArgument("name pattern '" + std::string(pattern) + "': unbalanced '}'");
    if (c != '{') {
      literal += c;
      continue;
    }
    std::size_t close = pattern.find('}', i);
    if (close == std::string_view::npos)
      return Status::InvalidArgument("name pattern '" + std::string(pattern) + "': unbalanced '{'");
    std::string field(pattern.substr(i + 1, close - i - 1));
    if (!valid_key(field))
      return Status::InvalidArgument("name pattern '" + std::string(pattern) + "': bad field name '" + field + "'");
    for (const auto& f : p.fields_)
      if (f == field)
        return Status::InvalidArgument("name pattern '" + std::string(pattern) + "': field '" + field + "' repeated");
    if (!p.fields_.empty() && literal.empty())
      return Status::InvalidArgument("name pattern '" + std::string(pattern) +
                                     "': placeholders need a literal between them");
    p.literals_.push_back(std::move(literal));
    literal.clear();
    p.fields_.push_back(std::move(field));
    i = close;
  }
  p.literals_.push_back(std::move(literal));
  if (p.fields_.empty()) p.literals_.clear();  // a pattern without fields yields no tags
  return p;
}

TagMap NamePattern::match(std::string_view stem) const {
  TagMap out;
  if (fields_.empty()) return out;
  const std::string& head = literals_.front();
  if (stem.compare(0, head.size(), head) != 0) return out;
  std::vector<char> failed(fields_.size() * (stem.size() + 1), 0);
  if (!match_from(literals_, fields_, stem, 0, head.size(), failed, out)) out.clear();
  return out;
}

Result<std::pair<std::string, std::string>> parse_tag(std::string_view text) {
  auto eq = text.find('=');
  if (eq == std::string_view::npos)
    return Status::InvalidArgument("tag '" + std::string(text) + "': expected key=value");
  std::string key(text.substr(0, eq)), value(text.substr(eq + 1));
  if (!valid_key(key))
    return Status::InvalidArgument("tag '" + std::string(text) + "': key must be [A-Za-z0-9_.-]+");
  if (value.find('\n') != std::string::npos || value.find('\r') != std::string::npos)
    return Status::InvalidArgument("tag '" + key + "': value contains a newline");
  return std::make_pair(std::move(key), std::move(value));
}

namespace {

// Splits one CSV record; returns false on an unterminated quote.
bool split_csv_line(std::string_view line, std::vector<std::string>& cells) {
  cells.clear();
  std::string cell;
  bool quoted = false;
  for (std::size_t i = 0; i < line.size(); ++i) {
    char c = line[i];
    if (quoted) {
      if (c == '"' && i + 1 < line.size() && line[i + 1] == '"') {
        cell += '"';
        ++i;
      } else if (c == '"') {
        quoted = false;
      } else {
        cell += c;
      }
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      cells.push_back(std::move(cell));
      cell.clear();
    } else {
      cell += c;
    }
  }
  cells.push_back(std::move(cell));
  return !quoted;
}

}  // namespace

Result<Manifest> Manifest::parse(std::string_view text, std::string_view source_name) {
  Manifest m;
  std::vector<std::string> header, cells;
  std::size_t line_no = 0, pos = 0;
  auto where = [&] { return std::string(source_name) + ":" + std::to_string(line_no) + ": "; };
  while (pos < text.size()) {
    std::size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    std::string_view line = text.substr(pos, end - pos);
    pos = end + 1;
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (line.empty()) continue;
    if (!split_csv_line(line, cells)) return Status::InvalidArgument(where() + "unterminated quote");
    if (header.empty()) {
      header = cells;
      if (header.size() < 2 || header[0] != "file")
        return Status::InvalidArgument(where() + "header must be 'file,<tag>,...'");
      for (std::size_t i = 1; i < header.size(); ++i)
        if (!valid_key(header[i])) return Status::InvalidArgument(where() + "bad tag name '" + header[i] + "'");
      continue;
    }
    if (cells.size() != header.size())
      return Status::InvalidArgument(where() + "expected " + std::to_string(header.size()) + " fields, found " +
                                     std::to_string(cells.size()));
    TagMap tags;
    for (std::size_t i = 1; i < cells.size(); ++i)
      if (!cells[i].empty()) tags[header[i]] = cells[i];
    m.rows_[cells[0]] = std::move(tags);
  }
  if (header.empty()) return Status::InvalidArgument(std::string(source_name) + ": empty manifest");
  return m;
}

Result<Manifest> Manifest::load(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) return Status::NotFound("manifest " + file.string() + ": cannot open");
  std::ostringstream ss;
  ss << in.rdbuf();
  return parse(ss.str(), file.string());
}

TagMap Manifest::lookup(const std::filesystem::path& file) const {
  if (auto it = rows_.find(file.filename().string()); it != rows_.end()) return it->second;
  if (auto it = rows_.find(file.stem().string()); it != rows_.end()) return it->second;
  return {};
}

Result<TagRulesCompiled> TagRulesCompiled::compile(const TagRules& rules) {
  TagRulesCompiled c;
  for (const auto& [k, v] : rules.fixed) {
    auto tag = parse_tag(k + "=" + v);
    if (!tag.ok()) return tag.status();
    c.fixed_[k] = v;
  }
  if (!rules.name_pattern.empty()) {
    auto p = NamePattern::compile(rules.name_pattern);
    if (!p.ok()) return p.status();
    c.pattern_ = std::move(*p);
  }
  if (rules.manifest) {
    auto m = Manifest::load(*rules.manifest);
    if (!m.ok()) return m.status();
    c.manifest_ = std::move(*m);
  }
  return c;
}

TagMap TagRulesCompiled::tags_for(const std::filesystem::path& file) const {
  TagMap out = fixed_;
  for (auto& [k, v] : pattern_.match(file.stem().string())) out[k] = v;
  if (manifest_)
    for (auto& [k, v] : manifest_->lookup(file)) out[k] = v;
  return out;
}

}  // namespace mocapdb::db
