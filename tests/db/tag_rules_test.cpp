#include <doctest/doctest.h>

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

TEST_CASE("Name pattern match is polynomial: a failing stem with many placeholders returns at once") {
  // 24 fields separated by '_' and a final literal the stem lacks: a plain
  // backtracking matcher tries every split of 255 characters into 24 parts
  // (~1e31), which hung the fuzzer. Failed (field, position) pairs are
  // remembered, so this is at most fields x positions^2 steps.
  std::string pattern;
  for (int i = 0; i < 24; ++i) pattern += "{f" + std::to_string(i) + "}_";
  pattern += "end";
  auto p = NamePattern::compile(pattern);
  REQUIRE(p.ok());
  std::string stem(255, '_');
  CHECK(p->match(stem).empty());
  stem.replace(stem.size() - 3, 3, "end");
  auto tags = p->match(stem);  // now it matches: shortest-first puts one '_' in each field but the last
  REQUIRE(tags.size() == 24);
  CHECK(tags["f0"] == "_");
  CHECK(tags["f23"] == std::string(255 - 3 - 1 - 2 * 23, '_'));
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
