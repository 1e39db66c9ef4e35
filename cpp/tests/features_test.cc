#include "gsvloc/features.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>
#include <stdexcept>
#include <tuple>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/features2d.hpp>

namespace gsvloc {
namespace {

// A textured test image: random blobs on grey.
std::vector<std::uint8_t> Texture(int w, int h, unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<std::uint8_t> image(static_cast<size_t>(w) * h, 128);
  for (int k = 0; k < 300; ++k) {
    const int cx = rng() % w, cy = rng() % h, r = 2 + rng() % 8;
    const std::uint8_t v = rng() & 0xff;
    for (int y = std::max(0, cy - r); y < std::min(h, cy + r); ++y) {
      for (int x = std::max(0, cx - r); x < std::min(w, cx + r); ++x) {
        if ((x - cx) * (x - cx) + (y - cy) * (y - cy) <= r * r) image[y * w + x] = v;
      }
    }
  }
  return image;
}

TEST(Features, ExtractionIsDeterministicAndSerialises) {
  const auto pixels = Texture(320, 240, 1);
  const auto view = ImageView<std::uint8_t>::Packed(pixels.data(), 240, 320, 1);
  SiftOptions options;
  const Features a = ExtractFeatures(view, options);
  const Features b = ExtractFeatures(view, options);
  ASSERT_GT(a.size(), 50);
  EXPECT_EQ(a.xy, b.xy);
  EXPECT_EQ(a.descriptors, b.descriptors);
  std::string error;
  EXPECT_TRUE(a.Check(&error)) << error;
  const Features c = Features::Deserialize(a.Serialize());
  EXPECT_EQ(c.xy, a.xy);
  EXPECT_EQ(c.descriptors, a.descriptors);
  std::string bytes = a.Serialize();
  bytes.pop_back();
  EXPECT_THROW(Features::Deserialize(bytes), std::invalid_argument);
  EXPECT_THROW(Features::Deserialize("GSVF"), std::invalid_argument);
}

// The single pass (detectAndCompute, OpenCV's own cut at max_features) gives
// the keypoints and descriptors of two passes: detect every keypoint, sort,
// keep the max_features strongest, then describe those.
TEST(Features, OnePassEqualsDetectingSortingAndDescribing) {
  const auto pixels = Texture(640, 480, 7);
  const auto view = ImageView<std::uint8_t>::Packed(pixels.data(), 480, 640, 1);
  for (const int max_features : {0, 150}) {
    SiftOptions options;  // plain SIFT descriptors (root_sift off)
    options.max_features = max_features;
    const Features one = ExtractFeatures(view, options);
    const cv::Mat grey(480, 640, CV_8UC1, const_cast<std::uint8_t*>(pixels.data()));
    auto sift = cv::SIFT::create(0, options.num_octave_layers, options.contrast_threshold, options.edge_threshold,
                                 options.sigma);
    std::vector<cv::KeyPoint> keypoints;
    sift->detect(grey, keypoints);
    std::sort(keypoints.begin(), keypoints.end(), [](const cv::KeyPoint& a, const cv::KeyPoint& b) {
      return std::make_tuple(-a.response, a.pt.y, a.pt.x, a.size, a.angle, a.octave) <
             std::make_tuple(-b.response, b.pt.y, b.pt.x, b.size, b.angle, b.octave);
    });
    if (max_features > 0) keypoints.resize(std::min<size_t>(keypoints.size(), max_features));
    cv::Mat descriptors;
    sift->compute(grey, keypoints, descriptors);
    ASSERT_GT(keypoints.size(), 100u);
    ASSERT_EQ(one.size(), static_cast<int>(keypoints.size())) << "max_features " << max_features;
    for (int i = 0; i < one.size(); ++i) {
      ASSERT_EQ(one.xy[2 * i], keypoints[i].pt.x) << i;
      ASSERT_EQ(one.xy[2 * i + 1], keypoints[i].pt.y) << i;
      ASSERT_EQ(one.response[i], keypoints[i].response) << i;
      ASSERT_EQ(std::memcmp(&one.descriptors[static_cast<size_t>(i) * Features::kDescriptorSize],
                            descriptors.ptr<float>(i), Features::kDescriptorSize * sizeof(float)), 0)
          << "descriptor " << i;
    }
  }
}

// Strips in two threads: deterministic, and away from the cut the same
// keypoints and descriptors as the one pass.
TEST(Features, StripsInThreadsGiveTheOnePassKeypoints) {
  const auto pixels = Texture(640, 480, 11);
  const auto view = ImageView<std::uint8_t>::Packed(pixels.data(), 480, 640, 1);
  SiftOptions one_pass;
  one_pass.max_features = 0;
  SiftOptions strips = one_pass;
  strips.num_threads = 2;
  const Features a = ExtractFeatures(view, one_pass);
  const Features b = ExtractFeatures(view, strips);
  const Features c = ExtractFeatures(view, strips);
  EXPECT_EQ(b.xy, c.xy);
  EXPECT_EQ(b.descriptors, c.descriptors);
  ASSERT_GT(a.size(), 200);
  // Keypoints further than 3 descriptor radii (about 32 scale units) from the cut at x = 320.
  int far = 0, found = 0;
  for (int i = 0; i < a.size(); ++i) {
    if (std::abs(a.xy[2 * i] - 320.0f) < 32.0f * a.scale[i] + 8.0f) continue;
    ++far;
    for (int j = 0; j < b.size(); ++j) {
      if (std::abs(b.xy[2 * j] - a.xy[2 * i]) > 0.01f || std::abs(b.xy[2 * j + 1] - a.xy[2 * i + 1]) > 0.01f ||
          std::abs(b.scale[j] - a.scale[i]) > 0.01f * a.scale[i]) {
        continue;
      }
      double d2 = 0.0, n2 = 0.0;
      for (int k = 0; k < 128; ++k) {
        const double x = a.descriptors[static_cast<size_t>(i) * 128 + k];
        const double y = b.descriptors[static_cast<size_t>(j) * 128 + k];
        d2 += (x - y) * (x - y);
        n2 += x * x;
      }
      if (d2 <= 0.01 * n2) {  // within 10 % of the descriptor's norm
        ++found;
        break;
      }
    }
  }
  ASSERT_GT(far, 100);
  EXPECT_GE(found, 0.98 * far) << found << " of " << far;
  EXPECT_NEAR(b.size(), a.size(), 0.05 * a.size());
  SiftOptions bad;
  bad.num_threads = -1;
  EXPECT_FALSE(bad.Check(nullptr));
}

TEST(Features, MatchingIsDeterministicForASeedAndFindsTheShift) {
  // The same texture shifted by (7, 3) px: every true match has that offset.
  const int w = 320, h = 240;
  const auto base = Texture(w + 7, h + 3, 2);
  std::vector<std::uint8_t> left(static_cast<size_t>(w) * h), right(left.size());
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      left[y * w + x] = base[(y + 3) * (w + 7) + x + 7];
      right[y * w + x] = base[y * (w + 7) + x];
    }
  }
  SiftOptions sift;
  const Features a = ExtractFeatures(ImageView<std::uint8_t>::Packed(left.data(), h, w, 1), sift);
  const Features b = ExtractFeatures(ImageView<std::uint8_t>::Packed(right.data(), h, w, 1), sift);
  MatchOptions options;
  const Matches m1 = MatchFeatures(a, b, options);
  options.num_threads = 1;
  const Matches m2 = MatchFeatures(a, b, options);
  EXPECT_EQ(m1.indices, m2.indices);
  ASSERT_GT(m1.size(), 30);
  int correct = 0;
  for (const auto& [i, j] : m1.indices) {
    const float dx = b.xy[2 * j] - a.xy[2 * i], dy = b.xy[2 * j + 1] - a.xy[2 * i + 1];
    correct += std::abs(dx - 7.0f) < 1.0f && std::abs(dy - 3.0f) < 1.0f;
  }
  EXPECT_GT(correct, 0.9 * m1.size());
  options.ratio = 2.0;
  EXPECT_THROW(MatchFeatures(a, b, options), std::invalid_argument);
}

TEST(Features, AMatchIndexKeepsItsForestsAndMatchesAsTheBareFeaturesDo) {
  // Two overlapping windows of one texture, 11 px apart.
  const int w = 320, h = 240;
  const auto base = Texture(w + 11, h, 3);
  std::vector<std::uint8_t> left(static_cast<size_t>(w) * h), right(left.size());
  for (int y = 0; y < h; ++y) {
    std::memcpy(&left[y * w], &base[y * (w + 11)], w);
    std::memcpy(&right[y * w], &base[y * (w + 11) + 11], w);
  }
  SiftOptions sift;
  const Features a = ExtractFeatures(ImageView<std::uint8_t>::Packed(left.data(), h, w, 1), sift);
  const Features b = ExtractFeatures(ImageView<std::uint8_t>::Packed(right.data(), h, w, 1), sift);
  const MatchIndex index_a(a), index_b(b);
  EXPECT_EQ(index_a.num_forests(), 0);  // built on first use
  for (const bool cross_check : {false, true}) {
    for (const int seed : {0, 5}) {
      MatchOptions options;
      options.cross_check = cross_check;
      options.seed = seed;
      options.num_threads = 1;
      const Matches bare = MatchFeatures(a, b, options);
      const Matches indexed = MatchFeatures(index_a, index_b, options);
      ASSERT_GT(bare.size(), 30);
      EXPECT_EQ(indexed.indices, bare.indices);
      EXPECT_EQ(indexed.distances, bare.distances);
    }
  }
  // b's forest for seeds 0 and 5; a's only for the cross checks.
  EXPECT_EQ(index_b.num_forests(), 2);
  EXPECT_EQ(index_a.num_forests(), 2);
  // Threads sharing both indices, each forest built once.
  MatchOptions options;
  options.cross_check = true;
  options.seed = 9;
  options.num_threads = 1;
  const Matches expected = MatchFeatures(a, b, options);
  std::vector<Matches> got(4);
  std::vector<std::thread> threads;
  for (auto& out : got) threads.emplace_back([&, out_ptr = &out] { *out_ptr = MatchFeatures(index_a, index_b, options); });
  for (auto& t : threads) t.join();
  for (const auto& m : got) EXPECT_EQ(m.indices, expected.indices);
  EXPECT_EQ(index_b.num_forests(), 3);
  Features bad = a;
  bad.descriptors[0] = NAN;
  EXPECT_THROW(MatchIndex{bad}, std::invalid_argument);
}

}  // namespace
}  // namespace gsvloc
