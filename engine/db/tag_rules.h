// Tags for imported clips: fixed key=value pairs, a file-stem pattern with
// {field} placeholders, and a CSV manifest. Pure functions, no storage.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "mocapdb/options.h"
#include "mocapdb/status.h"

namespace mocapdb::db {

using TagMap = std::map<std::string, std::string>;

// A compiled name pattern: literal pieces between {field} placeholders.
// "dataset-{dataset}_{content}_{style}_{id}" -> fields dataset, content, style, id.
class NamePattern {
 public:
  // InvalidArgument for an unbalanced brace, an empty or repeated field name,
  // or two placeholders with no literal between them (ambiguous).
  static Result<NamePattern> compile(std::string_view pattern);
  // Tags when the whole stem matches (placeholders take the shortest
  // non-empty text that lets the rest match); empty map when it does not.
  TagMap match(std::string_view stem) const;
  bool empty() const { return fields_.empty() && literals_.empty(); }

 private:
  std::vector<std::string> literals_;  // literals_.size() == fields_.size() + 1
  std::vector<std::string> fields_;
};

// A tag is stored under the LMDB key "key=value" (at most 511 bytes): keys
// take at most 128, values at most this many bytes.
inline constexpr std::size_t kMaxTagValueBytes = 256;

// "key=value" -> pair; InvalidArgument naming the text otherwise. Keys are
// [A-Za-z0-9_.-]+ of at most 128 characters; values any text without
// newlines, of at most kMaxTagValueBytes.
Result<std::pair<std::string, std::string>> parse_tag(std::string_view text);
// A key and a value given apart (an API call, not "key=value" text): the
// same rules, the key checked whole (a key "a=b" is refused, where
// parse_tag("a=b=c") would read key a).
Status check_tag(std::string_view key, std::string_view value);

// CSV manifest: header "file,key1,key2,...", one row per clip; the file
// column is a clip's file name, its stem or a path (lookup). Quoted fields
// ("a,b", "say ""x""") are supported, and a UTF-8 byte-order mark. Refused,
// naming the manifest and the line: a tag column given twice, a file listed
// twice, a row with another number of fields, a bad value (check_tag).
class Manifest {
 public:
  // A manifest of 1 million rows of 250 bytes fits; a larger file is refused unread.
  static constexpr std::uint64_t kMaxManifestBytes = std::uint64_t{256} << 20;
  // Every value is checked as check_tag checks it (errors name the line).
  static Result<Manifest> parse(std::string_view text, std::string_view source_name);
  // NotFound when the file does not exist; InvalidArgument for a directory,
  // FIFO or device, or a file over kMaxManifestBytes.
  static Result<Manifest> load(const std::filesystem::path& file);
  // Tags for a file: a row naming its path first (an absolute path, or a
  // relative one its path ends with: "bvh/131_02.bvh"), then its file name,
  // then its stem; empty if absent.
  TagMap lookup(const std::filesystem::path& file) const;
  // The line of the row lookup() takes the file's tags from; 0 for none.
  std::size_t line_for(const std::filesystem::path& file) const;
  // Every row as "SOURCE:LINE: NAME" (NAME as the row gives it, normalised),
  // keyed by line.
  std::map<std::size_t, std::string> row_names() const;
  std::size_t size() const { return lines_.size(); }

 private:
  struct Row {
    TagMap tags;
    std::size_t line = 0;
  };
  struct PathRow {
    std::filesystem::path path;  // lexically normal
    Row row;
  };
  const Row* find(const std::filesystem::path& file) const;
  std::string source_;
  std::map<std::string, Row> rows_;                        // by file name or stem
  std::map<std::string, std::vector<PathRow>> path_rows_;  // by the path's file name
  std::map<std::string, std::size_t> lines_;               // every row's name -> its line (repeats refused)
};

// All rules combined, in order fixed < pattern < manifest (later wins).
class TagRulesCompiled {
 public:
  static Result<TagRulesCompiled> compile(const TagRules& rules);
  TagMap tags_for(const std::filesystem::path& file) const;
  // The manifest, or null when the rules have none.
  const Manifest* manifest() const { return manifest_ ? &*manifest_ : nullptr; }

 private:
  TagMap fixed_;
  NamePattern pattern_;
  std::optional<Manifest> manifest_;
};

// "dataset,content" -> {"dataset", "content"} (empty pieces dropped): the
// keys of a class, as eval --tag and build's discriminant tag name them.
std::vector<std::string> split_tag_keys(const std::string& keys);

// A clip's class under those keys: its values joined by '/', or "" when it
// lacks one of them. Of two or more keys, a value's '/' and '\' are written
// "\/" and "\\" (one key: the value itself), so distinct value tuples never
// share a class.
std::string tag_class(const TagMap& tags, const std::vector<std::string>& keys);

}  // namespace mocapdb::db
