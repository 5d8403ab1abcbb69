#include "engine/db/tag_rules.h"

#include <algorithm>
#include <sstream>

#include "engine/io/file_text.h"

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

// Whether a field can end at `after`: its literal follows there and the
// fields after it match the rest of the text (`ok_next[q]`: they match from
// q; null for the last field, which must then end the text).
bool can_end_at(const std::string& literal, std::string_view text, const char* ok_next, std::size_t after) {
  std::size_t rest = after + literal.size();
  if (rest > text.size()) return false;
  bool rest_ok = ok_next ? ok_next[rest] != 0 : rest == text.size();
  return rest_ok && text.compare(after, literal.size(), literal) == 0;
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

// Shortest-first: each placeholder takes the shortest non-empty text that
// lets the rest match. Worked backwards, one sweep of the stem per field:
// ok[f][p] says fields f.. match stem[p..]; it holds when some end
// a in (p, size] has field f's literal at a and ok[f+1] after it. Then the
// fields are filled forwards, each with its first workable end. Steps:
// fields x stem length (x literal length for the comparisons), where trying
// every length at every (field, position) was fields x length^2.
TagMap NamePattern::match(std::string_view stem) const {
  TagMap out;
  if (fields_.empty()) return out;
  const std::string& head = literals_.front();
  if (stem.compare(0, head.size(), head) != 0) return out;
  const std::size_t n = stem.size(), fields = fields_.size();
  std::vector<char> ok(fields * (n + 1), 0);
  auto row = [&](std::size_t f) { return f < fields ? ok.data() + f * (n + 1) : nullptr; };
  for (std::size_t f = fields; f-- > 0;) {
    char* cur = row(f);
    const char* next = row(f + 1);
    const std::string& literal = literals_[f + 1];
    bool reachable = false;  // some end in (p, n] works
    for (std::size_t p = n; p-- > 0;) {
      reachable = reachable || can_end_at(literal, stem, next, p + 1);
      cur[p] = reachable;
    }
  }
  std::size_t pos = head.size();
  if (pos >= n || !row(0)[pos]) return out;
  for (std::size_t f = 0; f < fields; ++f) {
    const std::string& literal = literals_[f + 1];
    std::size_t after = pos + 1;  // ok[f][pos] promises an end in (pos, n]
    while (after <= n && !can_end_at(literal, stem, row(f + 1), after)) ++after;
    if (after > n) return {};
    out[fields_[f]] = std::string(stem.substr(pos, after - pos));
    pos = after + literal.size();
  }
  return out;
}

Result<std::pair<std::string, std::string>> parse_tag(std::string_view text) {
  auto eq = text.find('=');
  if (eq == std::string_view::npos)
    return Status::InvalidArgument("tag '" + std::string(text) + "': expected key=value");
  std::string key(text.substr(0, eq)), value(text.substr(eq + 1));
  MOCAPDB_RETURN_IF_ERROR(check_tag(key, value));
  return std::make_pair(std::move(key), std::move(value));
}

Status check_tag(std::string_view key, std::string_view value) {
  if (key.size() > 128)
    return Status::InvalidArgument("tag key of " + std::to_string(key.size()) + " characters (at most 128)");
  if (!valid_key(key))
    return Status::InvalidArgument("tag key '" + std::string(key) + "': must be [A-Za-z0-9_.-]+");
  if (value.find('\n') != std::string_view::npos || value.find('\r') != std::string_view::npos)
    return Status::InvalidArgument("tag '" + std::string(key) + "': value contains a newline");
  if (value.size() > kMaxTagValueBytes)
    return Status::InvalidArgument("tag '" + std::string(key) + "': value of " + std::to_string(value.size()) +
                                   " bytes (at most " + std::to_string(kMaxTagValueBytes) + ")");
  return Status::OK();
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
    if (line_no == 1 && line.starts_with("\xEF\xBB\xBF")) line.remove_prefix(3);  // a UTF-8 BOM (spreadsheets write one)
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (line.empty()) continue;
    if (!split_csv_line(line, cells)) return Status::InvalidArgument(where() + "unterminated quote");
    if (header.empty()) {
      header = cells;
      if (header.size() < 2 || header[0] != "file")
        return Status::InvalidArgument(where() + "header must be 'file,<tag>,...'");
      for (std::size_t i = 1; i < header.size(); ++i) {
        if (!valid_key(header[i])) return Status::InvalidArgument(where() + "bad tag name '" + header[i] + "'");
        if (std::find(header.begin() + 1, header.begin() + static_cast<std::ptrdiff_t>(i), header[i]) !=
            header.begin() + static_cast<std::ptrdiff_t>(i))
          return Status::InvalidArgument(where() + "tag column '" + header[i] + "' given twice");
      }
      continue;
    }
    if (cells.size() != header.size())
      return Status::InvalidArgument(where() + "expected " + std::to_string(header.size()) + " fields, found " +
                                     std::to_string(cells.size()));
    TagMap tags;
    for (std::size_t i = 1; i < cells.size(); ++i) {
      if (cells[i].empty()) continue;
      if (Status bad = check_tag(header[i], cells[i]); !bad.ok()) return Status::InvalidArgument(where() + bad.message());
      tags[header[i]] = cells[i];
    }
    const std::filesystem::path named = std::filesystem::path(cells[0]).lexically_normal();
    if (named.empty() || !named.has_filename())
      return Status::InvalidArgument(where() + "no file name in '" + cells[0] + "'");
    if (!named.is_absolute() && *named.begin() == "..")
      return Status::InvalidArgument(where() + "'" + cells[0] + "': a relative path names the file's last folders (no '..')");
    const std::string key = named.has_parent_path() ? named.string() : named.filename().string();
    if (!m.lines_.emplace(key, line_no).second)
      return Status::InvalidArgument(where() + "'" + cells[0] + "' listed again (line " +
                                     std::to_string(m.lines_[key]) + ")");
    if (named.has_parent_path())
      m.path_rows_[named.filename().string()].push_back({named, {std::move(tags), line_no}});
    else
      m.rows_[key] = {std::move(tags), line_no};
  }
  m.source_ = source_name;
  if (header.empty()) return Status::InvalidArgument(std::string(source_name) + ": empty manifest");
  return m;
}

Result<Manifest> Manifest::load(const std::filesystem::path& file) {
  // A regular file of bounded size (a FIFO or /dev/zero would be read forever).
  auto text = io::read_file_text(file, kMaxManifestBytes);
  if (!text.ok()) {
    std::error_code ec;
    if (!std::filesystem::exists(file, ec)) return Status::NotFound("manifest " + file.string() + ": cannot open");
    return text.status().WithContext("manifest");
  }
  return parse(*text, file.string());
}

namespace {
// `row` names `file`: the same absolute path, or (a relative row) the last
// components of the file's path.
bool names_file(const std::filesystem::path& row, const std::filesystem::path& file) {
  if (row.is_absolute()) return row == file;
  auto f = file.end(), r = row.end();
  while (r != row.begin()) {
    if (f == file.begin()) return false;
    if (*--r != *--f) return false;
  }
  return true;
}
}  // namespace

const Manifest::Row* Manifest::find(const std::filesystem::path& file) const {
  if (auto it = path_rows_.find(file.filename().string()); it != path_rows_.end()) {
    std::error_code ec;
    std::filesystem::path whole = std::filesystem::absolute(file, ec);
    whole = (ec ? file : whole).lexically_normal();
    const PathRow* best = nullptr;  // the most specific row: the longest path that names the file
    std::size_t best_parts = 0;
    for (const PathRow& row : it->second) {
      const auto parts = static_cast<std::size_t>(std::distance(row.path.begin(), row.path.end()));
      if (parts > best_parts && names_file(row.path, whole)) best = &row, best_parts = parts;
    }
    if (best) return &best->row;
  }
  if (auto it = rows_.find(file.filename().string()); it != rows_.end()) return &it->second;
  if (auto it = rows_.find(file.stem().string()); it != rows_.end()) return &it->second;
  return nullptr;
}

TagMap Manifest::lookup(const std::filesystem::path& file) const {
  const Row* row = find(file);
  return row ? row->tags : TagMap{};
}

std::size_t Manifest::line_for(const std::filesystem::path& file) const {
  const Row* row = find(file);
  return row ? row->line : 0;
}

std::map<std::size_t, std::string> Manifest::row_names() const {
  std::map<std::size_t, std::string> out;
  for (const auto& [name, line] : lines_) out[line] = source_ + ":" + std::to_string(line) + ": " + name;
  return out;
}

Result<TagRulesCompiled> TagRulesCompiled::compile(const TagRules& rules) {
  TagRulesCompiled c;
  for (const auto& [k, v] : rules.fixed) {
    MOCAPDB_RETURN_IF_ERROR(check_tag(k, v));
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

std::vector<std::string> split_tag_keys(const std::string& keys) {
  std::vector<std::string> out;
  std::stringstream ss(keys);
  for (std::string k; std::getline(ss, k, ',');)
    if (!k.empty()) out.push_back(k);
  return out;
}

std::string tag_class(const TagMap& tags, const std::vector<std::string>& keys) {
  std::string out;
  for (std::size_t i = 0; i < keys.size(); ++i) {
    auto it = tags.find(keys[i]);
    if (it == tags.end()) return "";
    if (i) out += '/';
    if (keys.size() == 1) {
      out += it->second;
      continue;
    }
    // Of several values, '/' and '\' are escaped so that ("a/b", "c") and
    // ("a", "b/c") stay two classes.
    for (char ch : it->second) {
      if (ch == '/' || ch == '\\') out += '\\';
      out += ch;
    }
  }
  return out;
}

}  // namespace mocapdb::db

namespace mocapdb {
Status check_tag(std::string_view key, std::string_view value) { return db::check_tag(key, value); }
Status check_name_pattern(std::string_view pattern) { return db::NamePattern::compile(pattern).status(); }
}  // namespace mocapdb
