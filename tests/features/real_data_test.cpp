// Real data (../shared/data): features of every Bandai and CMU clip are
// finite with the expected frame counts, and the root/hand slots mean what
// features.h says on the labelled Bandai contents (walk vs walk-back vs
// walk-left/right, turns, one-handed waves).
#include <doctest/doctest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>

#include "engine/features/features.h"
#include "engine/io/motion_reader.h"
#include "engine/skeleton/skeleton.h"
#include "skeleton/motion_builder.h"
#include "test_support.h"

using namespace mocapdb;
using J = skeleton::CanonicalJoint;
namespace fs = std::filesystem;

namespace {

struct ContentStats {
  int clips = 0, agree = 0;
};

// The Bandai content label: "dataset-1_walk-back_happy_001.bvh" -> "walk-back".
std::string content_of(const fs::path& file) {
  const std::string name = file.stem().string();
  const size_t a = name.find('_');
  const size_t b = name.find('_', a + 1);
  return name.substr(a + 1, b - a - 1);
}

double mean_slot(const features::ClipFeatures& f, int offset, J joint, int axis) {
  double sum = 0;
  for (uint32_t t = 0; t < f.frames; ++t) sum += f.values[size_t{t} * features::kFeatureDim + offset + skeleton::index_of(joint) * 3 + axis];
  return sum / f.frames;
}

// What the label predicts about the clip's features; nullopt when nothing.
std::optional<bool> label_agrees(const std::string& content, const features::ClipFeatures& f) {
  using features::kPositionOffset;
  using features::kVelocityOffset;
  const double lateral = mean_slot(f, kVelocityOffset, J::kRoot, 0);
  const double yaw_rate = mean_slot(f, kVelocityOffset, J::kRoot, 1);
  const double forward = mean_slot(f, kVelocityOffset, J::kRoot, 2);
  const double left_hand = mean_slot(f, kPositionOffset, J::kLeftWrist, 1);
  const double right_hand = mean_slot(f, kPositionOffset, J::kRightWrist, 1);
  if (content == "walk" || content == "run" || content == "dash") return forward > std::abs(lateral);
  if (content == "walk-back") return -forward > std::abs(lateral);
  // Bandai's walk-left/right go diagonally forward (measured: lateral 0.12-0.46
  // heights/s, forward 0.2-0.9): the sign of the lateral slot separates them.
  if (content == "walk-left") return lateral > 0.1;
  if (content == "walk-right") return lateral < -0.1;
  if (content == "walk-turn-left") return yaw_rate > 0.2;
  if (content == "walk-turn-right") return yaw_rate < -0.2;
  if (content == "wave-left-hand" || content == "raise-up-left-hand") return left_hand > right_hand + 0.05;
  if (content == "wave-right-hand" || content == "raise-up-right-hand") return right_hand > left_hand + 0.05;
  return std::nullopt;
}

uint32_t expected_frames(const io::Motion& m, double fps) {
  return static_cast<uint32_t>(std::floor((m.frame_count - 1) * m.frame_time * fps + 1e-6)) + 1;
}

void check_clip(const fs::path& file, const io::Motion& motion, const features::ClipFeatures& f) {
  CHECK_MESSAGE(f.frames == expected_frames(motion, 10), file.filename().string());
  REQUIRE(f.values.size() == size_t{f.frames} * features::kFeatureDim);
  float largest = 0;
  bool finite = true;
  for (float v : f.values) finite = finite && std::isfinite(v), largest = std::max(largest, std::abs(v));
  CHECK_MESSAGE(finite, file.filename().string());
  CHECK_MESSAGE(largest < 50, file.filename().string() << " largest |feature| " << largest);
}

}  // namespace

TEST_CASE("real data: Bandai features are finite, 10 fps, and agree with the content labels") {
  const fs::path data = testing::require_data_dir();
  std::map<std::string, ContentStats> by_content;
  size_t clips = 0, output_frames = 0;
  double seconds = 0;
  for (const char* set : {"dataset-1", "dataset-2"}) {
    for (const auto& entry : fs::directory_iterator(data / "bandai" / set)) {
      if (entry.path().extension() != ".bvh") continue;
      auto motion = io::read_motion_file(entry.path());
      REQUIRE_MESSAGE(motion.ok(), motion.status().ToString());
      auto map = skeleton::map_to_canonical(*motion, entry.path().string());
      REQUIRE_MESSAGE(map.ok(), map.status().ToString());
      const auto start = std::chrono::steady_clock::now();
      auto f = features::compute_features(*motion, *map, {});
      seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      REQUIRE_MESSAGE(f.ok(), f.status().ToString());
      check_clip(entry.path(), *motion, *f);
      ++clips, output_frames += f->frames;
      const std::string content = content_of(entry.path());
      if (auto agrees = label_agrees(content, *f)) {
        ++by_content[content].clips;
        by_content[content].agree += *agrees;
      }
    }
  }
  CHECK(clips == 174 + 1049);
  for (const auto& [content, stats] : by_content) {
    MESSAGE(content << ": " << stats.agree << "/" << stats.clips << " clips agree with the label");
    CHECK_MESSAGE(stats.agree >= 0.9 * stats.clips, content);
  }
  MESSAGE("compute_features: " << clips << " clips, " << output_frames << " output frames in " << seconds
                               << " s (" << seconds / clips * 1e3 << " ms per clip)");
}

TEST_CASE("real data: CMU BVH and ASF/AMC features are finite at 10 fps; walks go forward") {
  const fs::path data = testing::require_data_dir();
  size_t clips = 0;
  for (const char* folder : {"cmu/bvh", "cmu/asf-amc"}) {
    for (const auto& entry : fs::directory_iterator(data / folder)) {
      const std::string ext = entry.path().extension().string();
      if (ext != ".bvh" && ext != ".amc") continue;
      auto motion = io::read_motion_file(entry.path());
      REQUIRE_MESSAGE(motion.ok(), motion.status().ToString());
      auto map = skeleton::map_to_canonical(*motion, entry.path().string());
      REQUIRE_MESSAGE(map.ok(), map.status().ToString());
      auto f = features::compute_features(*motion, *map, {});
      REQUIRE_MESSAGE(f.ok(), f.status().ToString());
      check_clip(entry.path(), *motion, *f);
      ++clips;
      // 131_01 and 131_02 are start-walk-stop (131_01 also crouches and turns):
      // while the body travels, it travels mostly forward in the heading frame.
      const std::string stem = entry.path().stem().string();
      if (stem == "131_01" || stem == "131_02") {
        double forward = 0, speed = 0;
        for (uint32_t t = 0; t < f->frames; ++t) {
          const float* root_velocity = f->values.data() + size_t{t} * features::kFeatureDim + features::kVelocityOffset;
          forward += root_velocity[2], speed += std::hypot(root_velocity[0], root_velocity[2]);
        }
        CHECK_MESSAGE(forward > 0.6 * speed, stem << " forward " << forward << " of travel " << speed);
      }
    }
  }
  CHECK(clips == 3 + 6);
}

TEST_CASE("real data: rotating a clip's yaw by 90 degrees and moving it leaves its features unchanged") {
  const fs::path data = testing::require_data_dir();
  const fs::path files[] = {data / "bandai/dataset-2/dataset-2_walk-turn-left_active_001.bvh",
                            data / "bandai/dataset-1/dataset-1_kick_normal_001.bvh",
                            data / "cmu/bvh/131_03.bvh", data / "cmu/asf-amc/pirouette.amc"};
  for (const fs::path& file : files) {
    auto motion = io::read_motion_file(file);
    REQUIRE_MESSAGE(motion.ok(), motion.status().ToString());
    auto map = skeleton::map_to_canonical(*motion, file.string());
    REQUIRE(map.ok());
    auto base = features::compute_features(*motion, *map, {});
    REQUIRE(base.ok());
    for (double yaw : {90.0, 37.0}) {  // 90 is nearly exact in double; 37 exercises rounding
      const io::Motion turned = testing::with_rigid_transform(*motion, yaw, 250, -400);
      auto turned_map = skeleton::map_to_canonical(turned, file.string());
      REQUIRE(turned_map.ok());
      auto moved = features::compute_features(turned, *turned_map, {});
      REQUIRE(moved.ok());
      REQUIRE(moved->frames == base->frames);
      float worst = 0;
      for (size_t i = 0; i < base->values.size(); ++i) worst = std::max(worst, std::abs(base->values[i] - moved->values[i]));
      CHECK_MESSAGE(worst < 1e-3, file.filename().string() << " yaw " << yaw << " worst difference " << worst);
    }
  }
}
