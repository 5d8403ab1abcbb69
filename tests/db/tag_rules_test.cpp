#include <doctest/doctest.h>

#include <chrono>
#include <string>

#include "engine/db/tag_rules.h"

using namespace mocapdb::db;

TEST_CASE("Bandai name pattern splits content with hyphens and the id") {
  auto p = NamePattern::compile("dataset-{dataset}_{content}_{style}_{id}");
  REQUIRE(p.ok());
  auto tags = p->match("dataset-2_walk-turn-left_active_007");
  CHECK(tags["dataset"] == "2");
  CHECK(tags["content"] == "walk-turn-left");
  CHECK(tags["style"] == "active");
  CHECK(tags["id"] == "007");
  CHECK(p->match("131_01").empty());
  CHECK(p->match("dataset-1_walk_normal").empty());  // too few fields
}

TEST_CASE("Name pattern errors are clear") {
  CHECK(NamePattern::compile("a{b").status().IsInvalidArgument());
  CHECK(NamePattern::compile("a}b").status().IsInvalidArgument());
  CHECK(NamePattern::compile("{a}{b}").status().IsInvalidArgument());
  CHECK(NamePattern::compile("{a}_{a}").status().IsInvalidArgument());
  CHECK(NamePattern::compile("{}").status().IsInvalidArgument());
}

TEST_CASE("Name pattern with a trailing literal") {
  auto p = NamePattern::compile("{subject}_{take}.clean");
  REQUIRE(p.ok());
  auto t = p->match("131_02.clean");
  CHECK(t["subject"] == "131");
  CHECK(t["take"] == "02");
}

namespace {

// "{f0}_{f1}_..._{fN-1}_end" against '_' x length: first without the final
// "end" (no match), then with it (shortest-first puts one '_' in each field
// but the last). Returns the seconds both matches took.
double check_underscore_fields(int fields, std::size_t length) {
  std::string pattern;
  for (int i = 0; i < fields; ++i) pattern += "{f" + std::to_string(i) + "}_";
  pattern += "end";
  auto p = NamePattern::compile(pattern);
  REQUIRE(p.ok());
  std::string stem(length, '_');
  auto start = std::chrono::steady_clock::now();
  CHECK(p->match(stem).empty());
  stem.replace(stem.size() - 3, 3, "end");
  auto tags = p->match(stem);
  double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  REQUIRE(tags.size() == static_cast<std::size_t>(fields));
  CHECK(tags["f0"] == "_");
  CHECK(tags["f" + std::to_string(fields - 2)] == "_");
  CHECK(tags["f" + std::to_string(fields - 1)] == std::string(length - 3 - 1 - 2 * (fields - 1), '_'));
  return seconds;
}

}  // namespace

TEST_CASE("Name pattern match is polynomial: a failing stem with many placeholders returns at once") {
  // 24 fields and a final literal the stem lacks: a plain backtracking
  // matcher tries every split of 255 characters into 24 parts (~1e31),
  // which hung the fuzzer.
  check_underscore_fields(24, 255);
}

TEST_CASE("Name pattern match is linear in the stem per placeholder: 1000 fields against 2047 characters") {
  // Remembering failed (field, position) pairs still left fields x
  // positions^2 steps (each pair tried every length): ~7e8 here (7.5 s in
  // a release build), and a 1.5 KB fuzz_tags input (200 fields, 255
  // characters) took 0.4 s under ASan. Matching now works backwards, one
  // sweep of the stem per field.
  double seconds = check_underscore_fields(1000, 2047);
  CHECK_MESSAGE(seconds < 1.0, "two matches took " << seconds << " s");
}

TEST_CASE("Name pattern: shortest-first choice with repeated literals") {
  auto p = NamePattern::compile("{a}-{b}-{c}.x");
  REQUIRE(p.ok());
  auto t = p->match("1-2-3-4-5.x");
  CHECK(t["a"] == "1");
  CHECK(t["b"] == "2");
  CHECK(t["c"] == "3-4-5");
  CHECK(p->match("1-2.x").empty());
  auto dashes = p->match("a-b--c.x");
  CHECK(dashes["b"] == "b");
  CHECK(dashes["c"] == "-c");
  auto head = NamePattern::compile("take{n}");
  REQUIRE(head.ok());
  CHECK(head->match("take12")["n"] == "12");
  CHECK(head->match("take").empty());
  CHECK(head->match("tak12").empty());
}

TEST_CASE("parse_tag") {
  auto t = parse_tag("content=walk back");
  REQUIRE(t.ok());
  CHECK(t->first == "content");
  CHECK(t->second == "walk back");
  CHECK(parse_tag("novalue").status().IsInvalidArgument());
  CHECK(parse_tag("bad key=x").status().IsInvalidArgument());
}

TEST_CASE("Manifest: quoted cells, lookup by name or stem, errors name the line") {
  auto m = Manifest::parse("file,content,note\r\nclip1.bvh,walk,\"slow, tired\"\nclip2,run,\"say \"\"hi\"\"\"\n",
                           "m.csv");
  REQUIRE(m.ok());
  CHECK(m->lookup("/x/clip1.bvh")["note"] == "slow, tired");
  CHECK(m->lookup("/y/clip2.amc")["content"] == "run");
  CHECK(m->lookup("/y/clip2.amc")["note"] == "say \"hi\"");
  CHECK(m->lookup("other.bvh").empty());
  auto bad = Manifest::parse("file,content\nclip1,walk,extra\n", "m.csv");
  REQUIRE_FALSE(bad.ok());
  CHECK(bad.status().message().find("m.csv:2:") != std::string::npos);
  CHECK(Manifest::parse("name,content\n", "m.csv").status().IsInvalidArgument());
}

TEST_CASE("tag_class: one key is its value; of several, distinct value tuples never share a class") {
  const std::vector<std::string> one{"content"}, two{"dataset", "content"};
  CHECK(tag_class({{"dataset", "d1"}, {"content", "walk"}}, two) == "d1/walk");
  CHECK(tag_class({{"content", "a/b"}}, one) == "a/b");
  CHECK(tag_class({{"content", "walk"}}, two).empty());  // lacks dataset
  const std::string left = tag_class({{"dataset", "a/b"}, {"content", "c"}}, two);
  const std::string right = tag_class({{"dataset", "a"}, {"content", "b/c"}}, two);
  CHECK(left == "a\\/b/c");
  CHECK(right == "a/b\\/c");
  CHECK(left != right);
  CHECK(tag_class({{"dataset", "a\\"}, {"content", "/c"}}, two) !=
        tag_class({{"dataset", "a\\/"}, {"content", "c"}}, two));
  CHECK(split_tag_keys(",dataset,,content,") == two);
}

TEST_CASE("tag values are bounded so that key=value fits an LMDB key; the manifest checks its cells") {
  const std::string longest(kMaxTagValueBytes, 'v'), too_long(kMaxTagValueBytes + 1, 'v');
  CHECK(check_tag(std::string(128, 'k'), longest).ok());  // 128 + 1 + 256 = 385 bytes, under 511
  mocapdb::Status refused = check_tag("note", too_long);
  CHECK(refused.IsInvalidArgument());
  CHECK(refused.message() == "tag 'note': value of 257 bytes (at most 256)");
  CHECK(parse_tag("note=" + too_long).status().IsInvalidArgument());
  CHECK(parse_tag("note=" + longest).ok());
  auto bad = Manifest::parse("file,note\nclip1,short\nclip2," + too_long + "\n", "m.csv");
  REQUIRE_FALSE(bad.ok());
  CHECK(bad.status().message() == "m.csv:3: tag 'note': value of 257 bytes (at most 256)");
  CHECK(Manifest::load("/dev/zero").status().message() == "manifest: /dev/zero: not a regular file");
  CHECK(Manifest::load("/no/such/manifest.csv").status().IsNotFound());
}

TEST_CASE("Manifest: a row may name a file by path; a BOM is accepted; a repeated column or file is refused") {
  auto m = Manifest::parse("\xEF\xBB\xBF" "file,content\n"
                           "/data/cmu/bvh/131_02.bvh,walk\n"
                           "bvh/131_03.bvh,hop\n"
                           "./131_01.bvh,start\n"
                           "131_03,other\n",
                           "m.csv");
  REQUIRE_MESSAGE(m.ok(), m.status().ToString());
  CHECK(m->size() == 4);
  CHECK(m->lookup("/data/cmu/bvh/131_02.bvh")["content"] == "walk");
  CHECK(m->lookup("/data/cmu/bvh/../bvh/131_02.bvh")["content"] == "walk");
  CHECK(m->lookup("/elsewhere/131_02.bvh").empty());             // an absolute row names one file
  CHECK(m->lookup("/x/cmu/bvh/131_03.bvh")["content"] == "hop");  // a relative row: the path's last parts
  CHECK(m->lookup("/x/cmu/131_03.bvh")["content"] == "other");    // not under bvh/: the stem row
  CHECK(m->lookup("/y/131_01.bvh")["content"] == "start");        // ./ is a plain name
  auto twice = Manifest::parse("file,content,content\nx,a,b\n", "m.csv");
  CHECK(twice.status().message() == "m.csv:1: tag column 'content' given twice");
  auto again = Manifest::parse("file,content\nx.bvh,a\n./x.bvh,b\n", "m.csv");
  CHECK(again.status().message() == "m.csv:3: './x.bvh' listed again (line 2)");
  CHECK(Manifest::parse("file,content\n/,a\n", "m.csv").status().IsInvalidArgument());
  CHECK(Manifest::parse("file,content\n../bvh/x.bvh,a\n", "m.csv").status().message().find("no '..'") !=
        std::string::npos);
  auto nested = Manifest::parse("file,content\nbvh/131_01.bvh,short\ncmu/bvh/131_01.bvh,long\n", "m.csv");
  REQUIRE(nested.ok());
  CHECK(nested->lookup("/d/cmu/bvh/131_01.bvh")["content"] == "long");  // the most specific row
  CHECK(nested->lookup("/d/other/bvh/131_01.bvh")["content"] == "short");
}
