#include "gsvloc/kvld.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <functional>
#include <iostream>
#include <map>
#include <memory>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace gsvloc {
namespace {

using MatchList = std::vector<std::pair<int, int>>;

// ---- Real data ---------------------------------------------------------------

// shared/data beside the repository: the repository root is this file's path
// minus cpp/tests/kvld_test.cc.
std::string DataPath(const std::string& relative) {
  const std::string file = __FILE__;
  const std::string suffix = "cpp/tests/kvld_test.cc";
  std::string root;
  if (file.size() >= suffix.size() &&
      file.compare(file.size() - suffix.size(), suffix.size(), suffix) == 0) {
    root = file.substr(0, file.size() - suffix.size());
  }
  if (root.empty()) root = "./";
  return root + "../shared/data/" + relative;
}

// A grey image with its OpenCV SIFT keypoints as gsvloc Features.
struct SiftImage {
  cv::Mat grey;
  Features features;
  cv::Mat descriptors;
  ImageView<std::uint8_t> view() const {
    return ImageView<std::uint8_t>::Packed(grey.data, grey.rows, grey.cols, 1);
  }
};

Features FeaturesFromKeypoints(const std::vector<cv::KeyPoint>& keypoints,
                               const cv::Mat& descriptors) {
  Features f;
  for (const cv::KeyPoint& k : keypoints) {
    f.xy.push_back(k.pt.x);
    f.xy.push_back(k.pt.y);
    f.scale.push_back(k.size / 2.0f);
    f.orientation_rad.push_back(static_cast<float>(k.angle * M_PI / 180.0));
    f.response.push_back(k.response);
  }
  f.descriptors.assign(descriptors.ptr<float>(),
                       descriptors.ptr<float>() + descriptors.total());
  return f;
}

SiftImage Sift(const cv::Mat& grey) {
  SiftImage image;
  image.grey = grey;
  std::vector<cv::KeyPoint> keypoints;
  cv::SIFT::create()->detectAndCompute(grey, cv::noArray(), keypoints,
                                       image.descriptors);
  image.features = FeaturesFromKeypoints(keypoints, image.descriptors);
  return image;
}

// Loads (once per process) and extracts SIFT; fails the test loudly when the
// file is missing.
const SiftImage* LoadSift(const std::string& relative) {
  static std::map<std::string, std::unique_ptr<SiftImage>> cache;
  auto it = cache.find(relative);
  if (it != cache.end()) return it->second.get();
  const std::string path = DataPath(relative);
  const cv::Mat grey = cv::imread(path, cv::IMREAD_GRAYSCALE);
  if (grey.empty()) {
    ADD_FAILURE() << "missing test data " << path
                  << " (shared/data must lie beside the repository)";
    return nullptr;
  }
  auto image = std::make_unique<SiftImage>(Sift(grey));
  return (cache[relative] = std::move(image)).get();
}

// Brute-force L2 matching with Lowe's ratio test at 0.8.
MatchList RatioMatch(const SiftImage& a, const SiftImage& b) {
  cv::BFMatcher matcher(cv::NORM_L2);
  std::vector<std::vector<cv::DMatch>> knn;
  matcher.knnMatch(a.descriptors, b.descriptors, knn, 2);
  MatchList matches;
  for (const auto& k : knn) {
    if (k.size() == 2 && k[0].distance < 0.8f * k[1].distance) {
      matches.emplace_back(k[0].queryIdx, k[0].trainIdx);
    }
  }
  return matches;
}

cv::Matx33d ReadHomography(const std::string& relative) {
  const std::string path = DataPath(relative);
  std::ifstream in(path);
  cv::Matx33d h;
  for (int i = 0; i < 9; ++i) {
    if (!(in >> h.val[i])) {
      ADD_FAILURE() << "cannot read homography " << path;
      return cv::Matx33d::eye();
    }
  }
  return h;
}

// Correct when the image-k point is within tol_px of H applied to the image-1
// point.
bool IsCorrect(const cv::Matx33d& h, const Features& a, const Features& b,
               std::pair<int, int> m, double tol_px = 5.0) {
  const cv::Vec3d p = h * cv::Vec3d(a.xy[2 * m.first], a.xy[2 * m.first + 1], 1.0);
  const double dx = p[0] / p[2] - b.xy[2 * m.second];
  const double dy = p[1] / p[2] - b.xy[2 * m.second + 1];
  return dx * dx + dy * dy < tol_px * tol_px;
}

struct Quality {
  int kept = 0;
  int correct_putative = 0;
  int kept_correct = 0;
  double precision() const { return kept > 0 ? double(kept_correct) / kept : 0.0; }
  double recall() const {
    return correct_putative > 0 ? double(kept_correct) / correct_putative : 0.0;
  }
};

Quality Evaluate(const cv::Matx33d& h, const SiftImage& a, const SiftImage& b,
                 const MatchList& matches, const KvldResult& result) {
  Quality q;
  for (std::size_t i = 0; i < matches.size(); ++i) {
    const bool correct = IsCorrect(h, a.features, b.features, matches[i]);
    q.correct_putative += correct;
    if (result.kept[i]) {
      ++q.kept;
      q.kept_correct += correct;
    }
  }
  return q;
}

MatchList InjectRandomMatches(MatchList matches, int count, int size_a,
                              int size_b, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> ia(0, size_a - 1), ib(0, size_b - 1);
  for (int i = 0; i < count; ++i) matches.emplace_back(ia(rng), ib(rng));
  return matches;
}

bool ThrowsInvalidArgumentWith(const std::function<void()>& f,
                               const std::string& needle) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    if (std::string(e.what()).find(needle) != std::string::npos) return true;
    ADD_FAILURE() << "message lacks '" << needle << "': " << e.what();
    return false;
  }
  return false;
}

void ExpectSameResult(const KvldResult& x, const KvldResult& y) {
  EXPECT_EQ(x.kept, y.kept);
  EXPECT_EQ(x.consistent_neighbours, y.consistent_neighbours);
  ASSERT_EQ(x.score.size(), y.score.size());
  for (std::size_t i = 0; i < x.score.size(); ++i) {
    if (std::isnan(x.score[i])) {
      EXPECT_TRUE(std::isnan(y.score[i])) << i;
    } else {
      EXPECT_EQ(x.score[i], y.score[i]) << i;
    }
  }
  EXPECT_EQ(x.passes, y.passes);
  EXPECT_EQ(x.inlier_rate_used, y.inlier_rate_used);
  EXPECT_EQ(x.k_used, y.k_used);
  EXPECT_EQ(x.num_vlds, y.num_vlds);
}

// A textured synthetic image: random discs on grey.
cv::Mat Texture(int width, int height, unsigned seed) {
  std::mt19937 rng(seed);
  cv::Mat image(height, width, CV_8UC1, cv::Scalar(128));
  for (int k = 0; k < 400; ++k) {
    cv::circle(image, cv::Point(rng() % width, rng() % height), 2 + rng() % 9,
               cv::Scalar(rng() % 256), cv::FILLED);
  }
  return image;
}

// ---- Options -------------------------------------------------------------------

TEST(KvldOptions, DefaultsAreTheReferenceParameters) {
  const KvldOptions o;
  EXPECT_DOUBLE_EQ(o.inlier_rate, 0.04);
  EXPECT_EQ(o.k, 3);
  EXPECT_DOUBLE_EQ(o.vld_threshold, 0.35);
  EXPECT_DOUBLE_EQ(o.geometric_threshold, 0.5);
  EXPECT_DOUBLE_EQ(o.min_dist_px, 10.0);
  EXPECT_EQ(o.max_connection, 20);
  EXPECT_DOUBLE_EQ(o.max_contrast, 300.0);
  EXPECT_DOUBLE_EQ(o.rescore_fraction, 0.3);
  EXPECT_DOUBLE_EQ(o.rescore_mean, 1.2);
  EXPECT_TRUE(o.geometric_verification);
  EXPECT_TRUE(o.unique_match);
  EXPECT_TRUE(o.retry);
  EXPECT_EQ(o.max_retries, 4);  // The reference calls the filter <= 5 times.
  std::string error;
  EXPECT_TRUE(o.Check(&error)) << error;
}

TEST(KvldOptions, CheckNamesTheBadField) {
  const auto rejects = [](void (*edit)(KvldOptions*), const std::string& field) {
    KvldOptions o;
    edit(&o);
    std::string error;
    EXPECT_FALSE(o.Check(&error)) << field;
    EXPECT_NE(error.find(field), std::string::npos) << error;
  };
  rejects([](KvldOptions* o) { o->inlier_rate = 0.0; }, "inlier_rate");
  rejects([](KvldOptions* o) { o->inlier_rate = 1.5; }, "inlier_rate");
  rejects([](KvldOptions* o) { o->inlier_rate = NAN; }, "inlier_rate");
  rejects([](KvldOptions* o) { o->k = 0; }, "k must");
  rejects([](KvldOptions* o) { o->vld_threshold = -1.0; }, "vld_threshold");
  rejects([](KvldOptions* o) { o->geometric_threshold = INFINITY; },
          "geometric_threshold");
  rejects([](KvldOptions* o) { o->min_dist_px = -1.0; }, "min_dist_px");
  rejects([](KvldOptions* o) { o->max_connection = 2; }, "max_connection");
  rejects([](KvldOptions* o) { o->max_contrast = 0.0; }, "max_contrast");
  rejects([](KvldOptions* o) { o->rescore_fraction = 1.1; }, "rescore_fraction");
  rejects([](KvldOptions* o) { o->rescore_mean = NAN; }, "rescore_mean");
  rejects([](KvldOptions* o) { o->max_retries = -1; }, "max_retries");
  rejects([](KvldOptions* o) { o->num_threads = -2; }, "num_threads");
  KvldOptions o;
  EXPECT_TRUE(o.Check(nullptr));
  o.k = -1;
  EXPECT_FALSE(o.Check(nullptr));  // A null error pointer is fine.
}

// ---- Pyramid -------------------------------------------------------------------

// The reference's level image: box means of ratio x ratio pixels from a double
// integral image, bilinearly interpolated.
std::vector<double> ReferenceBoxLevel(const cv::Mat& grey, double ratio, int w,
                                      int h) {
  const int W = grey.cols, H = grey.rows;
  std::vector<double> sums(static_cast<std::size_t>(W + 1) * (H + 1), 0.0);
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      sums[(y + 1) * (W + 1) + x + 1] = grey.at<std::uint8_t>(y, x) +
                                        sums[y * (W + 1) + x + 1] +
                                        sums[(y + 1) * (W + 1) + x] -
                                        sums[y * (W + 1) + x];
    }
  }
  const auto at = [&](double x, double y) {
    x = std::min(x, double(W));
    y = std::min(y, double(H));
    const int ix = std::min(int(x), W - 1), iy = std::min(int(y), H - 1);
    const double fx = x - ix, fy = y - iy;
    const auto s = [&](int yy, int xx) { return sums[yy * (W + 1) + xx]; };
    return s(iy, ix) * (1 - fx) * (1 - fy) + s(iy, ix + 1) * fx * (1 - fy) +
           s(iy + 1, ix) * (1 - fx) * fy + s(iy + 1, ix + 1) * fx * fy;
  };
  std::vector<double> out(static_cast<std::size_t>(w) * h);
  for (int j = 0; j < h; ++j) {
    for (int i = 0; i < w; ++i) {
      const double x0 = i * ratio, x1 = (i + 1) * ratio;
      const double y0 = j * ratio, y1 = (j + 1) * ratio;
      out[j * w + i] =
          (at(x1, y1) - at(x0, y1) - at(x1, y0) + at(x0, y0)) / (ratio * ratio);
    }
  }
  return out;
}

TEST(KvldPyramid, LevelsAreTheReferenceBoxPyramid) {
  const cv::Mat grey = Texture(250, 190, 3);
  const KvldPyramid pyramid(
      ImageView<std::uint8_t>::Packed(grey.data, grey.rows, grey.cols, 1), 1);
  EXPECT_EQ(pyramid.width(), 250);
  EXPECT_EQ(pyramid.height(), 190);
  // int(log2(250 / 5)) + 1 = 6 levels.
  ASSERT_EQ(pyramid.num_levels(), 6);
  for (int k = 0; k < pyramid.num_levels(); ++k) {
    const KvldPyramid::Level& level = pyramid.level(k);
    const double ratio = std::pow(std::sqrt(2.0), k);
    EXPECT_DOUBLE_EQ(level.ratio, ratio);
    EXPECT_EQ(level.width, static_cast<int>(250 / ratio));
    EXPECT_EQ(level.height, static_cast<int>(190 / ratio));
    const int w = level.width, h = level.height;
    const std::vector<double> box =
        k == 0 ? std::vector<double>() : ReferenceBoxLevel(grey, ratio, w, h);
    const auto value = [&](int x, int y) {
      return k == 0 ? double(grey.at<std::uint8_t>(y, x)) : box[y * w + x];
    };
    double max_error = 0.0;
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        const float m = level.magnitude[y * w + x];
        const float a = level.angle_bins[y * w + x];
        ASSERT_GE(a, 0.0f);
        ASSERT_LT(a, 24.0f);
        if (x == 0 || y == 0 || x == w - 1 || y == h - 1) {
          ASSERT_EQ(m, 0.0f) << "border " << x << "," << y;
          continue;
        }
        const double gx = value(x + 1, y) - value(x - 1, y);
        const double gy = value(x, y + 1) - value(x, y - 1);
        max_error = std::max(max_error, std::abs(m - std::hypot(gx, gy)));
        if (std::hypot(gx, gy) > 1.0) {
          double angle = std::atan2(gy, gx) * 24.0 / (2.0 * M_PI);
          if (angle < 0) angle += 24.0;
          double diff = std::abs(a - angle);
          diff = std::min(diff, 24.0 - diff);
          ASSERT_LT(diff, 1e-3) << k << ": " << x << "," << y;
        }
      }
    }
    EXPECT_LT(max_error, 2e-3) << "level " << k;
  }
}

TEST(KvldPyramid, LevelForRadiusFollowsTheReference) {
  const cv::Mat grey = Texture(640, 480, 4);
  const KvldPyramid p(
      ImageView<std::uint8_t>::Packed(grey.data, grey.rows, grey.cols, 1));
  ASSERT_EQ(p.num_levels(), 8);  // int(log2(128)) + 1
  EXPECT_EQ(p.LevelForRadius(2.0), 0);
  EXPECT_EQ(p.LevelForRadius(5.0), 0);
  EXPECT_EQ(p.LevelForRadius(7.0), 0);    // (5, 7.07]
  EXPECT_EQ(p.LevelForRadius(7.1), 1);    // (7.07, 10]
  EXPECT_EQ(p.LevelForRadius(10.0), 1);
  EXPECT_EQ(p.LevelForRadius(10.01), 2);
  EXPECT_EQ(p.LevelForRadius(1e6), 7);    // Capped at the coarsest.
  EXPECT_EQ(p.LevelForRadius(NAN), 0);
  EXPECT_EQ(p.LevelForRadius(INFINITY), 7);
  // On its level a disk is at most 7.07 px (until the cap).
  for (double r = 2.0; r <= 5.0 * std::pow(std::sqrt(2.0), 8); r *= 1.07) {
    const int k = p.LevelForRadius(r);
    EXPECT_LE(r / p.level(k).ratio, 5.0 * std::sqrt(2.0) + 1e-9) << r;
  }
  EXPECT_THROW(p.level(8), std::out_of_range);
  EXPECT_GT(p.memory_bytes(), 2u * 640 * 480 * sizeof(float));
}

TEST(KvldPyramid, ColourAndStridedViewsGiveTheGreyPyramid) {
  const cv::Mat grey = Texture(97, 61, 5);
  // BGR and BGRA with identical channels are the grey image.
  cv::Mat bgr, bgra;
  cv::cvtColor(grey, bgr, cv::COLOR_GRAY2BGR);
  cv::cvtColor(grey, bgra, cv::COLOR_GRAY2BGRA);
  const KvldPyramid p1(
      ImageView<std::uint8_t>::Packed(grey.data, grey.rows, grey.cols, 1));
  const KvldPyramid p3(
      ImageView<std::uint8_t>::Packed(bgr.data, bgr.rows, bgr.cols, 3));
  const KvldPyramid p4(
      ImageView<std::uint8_t>::Packed(bgra.data, bgra.rows, bgra.cols, 4));
  // A strided view: a window of a larger image, flipped vertically.
  cv::Mat big(grey.rows + 10, grey.cols + 20, CV_8UC1, cv::Scalar(7));
  cv::Mat flipped;
  cv::flip(grey, flipped, 0);
  flipped.copyTo(big(cv::Rect(5, 3, grey.cols, grey.rows)));
  ImageView<std::uint8_t> window;
  window.data = big.ptr<std::uint8_t>(3 + grey.rows - 1) + 5;
  window.height = grey.rows;
  window.width = grey.cols;
  window.channels = 1;
  window.row_stride = -static_cast<std::ptrdiff_t>(big.step);
  window.col_stride = 1;
  const KvldPyramid ps(window);
  ASSERT_EQ(p1.num_levels(), p3.num_levels());
  for (int k = 0; k < p1.num_levels(); ++k) {
    for (const KvldPyramid* other : {&p3, &p4, &ps}) {
      const auto& m1 = p1.level(k).magnitude;
      const auto& m2 = other->level(k).magnitude;
      ASSERT_EQ(m1.size(), m2.size());
      for (std::size_t i = 0; i < m1.size(); ++i) {
        ASSERT_NEAR(m1[i], m2[i], 1e-3 * (1.0 + m1[i])) << k << " " << i;
      }
    }
  }
  // The colour weights: pure blue, green and red.
  for (int c = 0; c < 3; ++c) {
    cv::Mat colour(8, 8, CV_8UC3, cv::Scalar(0, 0, 0));
    colour(cv::Rect(4, 0, 4, 8)).setTo(cv::Scalar(c == 0 ? 100 : 0,
                                                  c == 1 ? 100 : 0,
                                                  c == 2 ? 100 : 0));
    const KvldPyramid p(
        ImageView<std::uint8_t>::Packed(colour.data, 8, 8, 3));
    const double expected = 100.0 * (c == 0 ? 0.114 : c == 1 ? 0.587 : 0.299);
    EXPECT_NEAR(p.level(0).magnitude[3 * 8 + 4], expected, 1e-3) << c;
  }
}

TEST(KvldPyramid, RejectsBadImages) {
  std::vector<std::uint8_t> pixels(16 * 16 * 2, 0);
  EXPECT_TRUE(ThrowsInvalidArgumentWith(
      [&] { KvldPyramid p{ImageView<std::uint8_t>{}}; }, "non-empty"));
  EXPECT_TRUE(ThrowsInvalidArgumentWith(
      [&] {
        KvldPyramid p(ImageView<std::uint8_t>::Packed(pixels.data(), 0, 16, 1));
      },
      "non-empty"));
  EXPECT_TRUE(ThrowsInvalidArgumentWith(
      [&] {
        KvldPyramid p(ImageView<std::uint8_t>::Packed(pixels.data(), 16, 16, 2));
      },
      "channels"));
  EXPECT_TRUE(ThrowsInvalidArgumentWith(
      [&] {
        KvldPyramid p(ImageView<std::uint8_t>::Packed(pixels.data(), 16, 16, 1),
                      -1);
      },
      "num_threads"));
  // Tiny images are fine: one level, all border.
  for (int size : {1, 2, 3, 9}) {
    const KvldPyramid p(
        ImageView<std::uint8_t>::Packed(pixels.data(), size, size, 1));
    EXPECT_EQ(p.num_levels(), size < 10 ? 1 : 2);
    const VirtualLineDescriptor v = ComputeVld(p, 0, 0, size - 1, size - 1);
    EXPECT_EQ(v.contrast, 0.0);
  }
}

// ---- VLD -----------------------------------------------------------------------

TEST(Vld, RampGradientsBinRelativeToTheSegment) {
  // I = 2x: gradient (4, 0) everywhere inside.
  cv::Mat ramp(120, 120, CV_8UC1);
  for (int y = 0; y < 120; ++y) {
    for (int x = 0; x < 120; ++x) ramp.at<std::uint8_t>(y, x) = 2 * x;
  }
  const KvldPyramid p(ImageView<std::uint8_t>::Packed(ramp.data, 120, 120, 1));
  // Along +x: the gradient is at 0 relative to the segment: all of each
  // disk's mass is in 24-bin 0 and 8-bin 0.
  VirtualLineDescriptor v = ComputeVld(p, 30, 60, 80, 60);
  EXPECT_EQ(v.level, 0);
  for (int i = 0; i < 10; ++i) {
    EXPECT_EQ(v.main_orientation[i], 0);
    EXPECT_FLOAT_EQ(v.descriptor[8 * i], v.weight[i]);
    for (int k = 1; k < 8; ++k) EXPECT_EQ(v.descriptor[8 * i + k], 0.0f);
  }
  // Along +y (down): the gradient is at -90 deg = 270 deg: 24-bin 18, 8-bin 6.
  v = ComputeVld(p, 60, 30, 60, 80);
  for (int i = 0; i < 10; ++i) {
    EXPECT_EQ(v.main_orientation[i], 18);
    EXPECT_FLOAT_EQ(v.descriptor[8 * i + 6], v.weight[i]);
  }
  // The disks' raw weights, brute force: the Gaussian-weighted magnitude (4)
  // sums. The reference puts keypoint (x, y) at pixel index (x + 0.5,
  // y + 0.5), disks at (i + 1) / 11 of the segment with radius L / 11.
  // Contrast is their sum over L.
  double disk[10] = {}, total = 0.0;
  const double r = 50.0 / 11.0;
  for (int i = 0; i < 10; ++i) {
    const double xc = 60.5, yc = 30.5 + (i + 1) / 11.0 * 50.0;
    for (int y = 1; y <= 118; ++y) {
      for (int x = 1; x <= 118; ++x) {
        const double d2 = (x - xc) * (x - xc) + (y - yc) * (y - yc);
        if (d2 <= r * r) disk[i] += 4.0 * std::exp(-d2 / (4.5 * r * r));
      }
    }
    total += disk[i];
  }
  for (int i = 0; i < 10; ++i) EXPECT_NEAR(v.weight[i], disk[i] / total, 1e-5) << i;
  EXPECT_NEAR(v.contrast, total / 50.0, 1e-4 * total / 50.0);
  EXPECT_NEAR(v.length_px, 50.0, 1e-4);
}

TEST(Vld, DistanceFormula) {
  VirtualLineDescriptor v1, v2;
  v1.contrast = v2.contrast = 10.0;
  for (int i = 0; i < 80; ++i) v1.descriptor[i] = v2.descriptor[i] = 1.0f / 80;
  for (int i = 0; i < 10; ++i) v1.weight[i] = v2.weight[i] = 0.1f;
  EXPECT_EQ(VldDistance(v1, v1), 0.0);
  // Orientation distance is circular: bins 0 and 23 are one bin apart.
  v1.main_orientation[4] = 0;
  v2.main_orientation[4] = 23;
  EXPECT_NEAR(VldDistance(v1, v2), 0.64 / 24 * 1 * 0.2, 1e-7);
  v2.main_orientation[4] = 12;
  EXPECT_NEAR(VldDistance(v1, v2), 0.64 / 24 * 12 * 0.2, 1e-7);
  v2.main_orientation[4] = 0;
  // The descriptor term uses floating-point abs: with the original's integer
  // abs on g++ these sub-unit differences would count as 0.
  v2.descriptor[0] += 0.01f;
  v2.descriptor[1] -= 0.01f;
  v2.descriptor[79] -= 0.004f;
  const double d = VldDistance(v1, v2);
  EXPECT_GT(d, 0.0);
  EXPECT_NEAR(d, 0.36 * 0.024, 1e-7);
  EXPECT_EQ(VldDistance(v1, v2), VldDistance(v2, v1));
  // Contrast limits: above max or <= 0 is rejected with 128.
  v2.contrast = 300.5;
  EXPECT_EQ(VldDistance(v1, v2), 128.0);
  EXPECT_LT(VldDistance(v1, v2, 301.0), 1.0);
  v2.contrast = 300.0;
  EXPECT_LT(VldDistance(v1, v2), 1.0);
  v2.contrast = 0.0;
  EXPECT_EQ(VldDistance(v1, v2), 128.0);
  EXPECT_EQ(VldDistance(v2, v1), 128.0);
}

TEST(Vld, RealDescriptorsAreNormalisedAndDistancesBehave) {
  const SiftImage* image = LoadSift("pairs/churchill/1.png");
  ASSERT_NE(image, nullptr);
  const KvldPyramid p(image->view());
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> ux(20, image->grey.cols - 20);
  std::uniform_real_distribution<double> uy(20, image->grey.rows - 20);
  int nonzero_descriptor_terms = 0;
  for (int t = 0; t < 200; ++t) {
    const double x0 = ux(rng), y0 = uy(rng);
    const double x1 = ux(rng), y1 = uy(rng);
    const VirtualLineDescriptor v = ComputeVld(p, x0, y0, x1, y1);
    const VirtualLineDescriptor w = ComputeVld(p, ux(rng), uy(rng), ux(rng), uy(rng));
    double dsum = 0, wsum = 0;
    for (float x : v.descriptor) dsum += x;
    for (float x : v.weight) wsum += x;
    ASSERT_NEAR(dsum, 1.0, 1e-4);
    ASSERT_NEAR(wsum, 1.0, 1e-4);
    ASSERT_GT(v.contrast, 0.0);
    EXPECT_EQ(VldDistance(v, v), 0.0);
    EXPECT_EQ(VldDistance(v, w, 1e9), VldDistance(w, v, 1e9));
    // The distance is exactly the notes' formula.
    double l1 = 0.0, orientation = 0.0;
    for (int i = 0; i < 80; ++i) l1 += std::fabs(v.descriptor[i] - w.descriptor[i]);
    for (int i = 0; i < 10; ++i) {
      const int d = std::abs(v.main_orientation[i] - w.main_orientation[i]);
      orientation += std::min(d, 24 - d) * (v.weight[i] + w.weight[i]);
    }
    EXPECT_NEAR(VldDistance(v, w, 1e9), 0.36 * l1 + 0.64 / 24 * orientation, 1e-5);
    nonzero_descriptor_terms += l1 > 0.01;
    // The reverse segment is another descriptor.
    EXPECT_GT(VldDistance(v, ComputeVld(p, x1, y1, x0, y0), 1e9), 0.0);
  }
  EXPECT_EQ(nonzero_descriptor_terms, 200);
}

TEST(Vld, TranslationMovesTheDescriptorWithTheImage) {
  const SiftImage* image = LoadSift("pairs/churchill/1.png");
  ASSERT_NE(image, nullptr);
  const cv::Mat crop = image->grey(cv::Rect(37, 53, 400, 300)).clone();
  const KvldPyramid full(image->view());
  const KvldPyramid cropped(
      ImageView<std::uint8_t>::Packed(crop.data, crop.rows, crop.cols, 1));
  // Level-0 segments (L <= 55 px) well inside the crop.
  const double pts[][4] = {{100, 100, 140, 120}, {200, 150, 190, 200},
                           {50.3, 60.7, 30.1, 90.2}, {300, 250, 310, 251}};
  for (const auto& s : pts) {
    const VirtualLineDescriptor v = ComputeVld(cropped, s[0], s[1], s[2], s[3]);
    const VirtualLineDescriptor u =
        ComputeVld(full, s[0] + 37, s[1] + 53, s[2] + 37, s[3] + 53);
    EXPECT_EQ(v.level, 0);
    EXPECT_LT(VldDistance(u, v), 1e-5);
    EXPECT_NEAR(u.contrast, v.contrast, 1e-4 * u.contrast);
  }
}

TEST(Vld, DisksOutsideTheImageAreSafe) {
  const SiftImage* image = LoadSift("pairs/ace/Ace_0.png");
  ASSERT_NE(image, nullptr);
  const KvldPyramid p(image->view());
  const double w = image->grey.cols, h = image->grey.rows;
  const double segments[][4] = {{0, 0, w - 1, h - 1},   {-0.5, -0.5, 3, 3},
                                {w - 0.5, 0, w - 0.5, h}, {0, h - 1, 400, h - 1},
                                {-300, -300, -200, -250}, {0, 0, 1e6, 1e6},
                                {10, 10, 10, 10},       {5, 5, 5, 20}};
  for (const auto& s : segments) {
    const VirtualLineDescriptor v = ComputeVld(p, s[0], s[1], s[2], s[3]);
    EXPECT_TRUE(std::isfinite(v.contrast));
    EXPECT_GE(v.contrast, 0.0);
    for (float x : v.descriptor) ASSERT_TRUE(std::isfinite(x));
  }
  EXPECT_EQ(ComputeVld(p, -300, -300, -200, -250).contrast, 0.0);
  EXPECT_EQ(ComputeVld(p, 10, 10, 10, 10).contrast, 0.0);  // Zero length.
  EXPECT_EQ(VldDistance(ComputeVld(p, 10, 10, 10, 10),
                        ComputeVld(p, 10, 10, 10, 10)),
            128.0);
  const VirtualLineDescriptor nan = ComputeVld(p, NAN, 0, 5, 5);
  EXPECT_EQ(nan.contrast, 0.0);
}

// ---- Geometric consistency --------------------------------------------------

// Features for n random points in a and their image under a similarity in b.
void SimilarPair(int n, double scale, double angle, Features* a, Features* b) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(0.0f, 400.0f), s(1.0f, 6.0f),
      o(0.0f, 6.28f);
  *a = Features();
  *b = Features();
  const double c = std::cos(angle), sn = std::sin(angle);
  for (int i = 0; i < n; ++i) {
    const float x = u(rng), y = u(rng);
    a->xy.push_back(x);
    a->xy.push_back(y);
    a->scale.push_back(s(rng));
    a->orientation_rad.push_back(o(rng));
    b->xy.push_back(static_cast<float>(scale * (c * x - sn * y) + 300.0));
    b->xy.push_back(static_cast<float>(scale * (sn * x + c * y) + 50.0));
    b->scale.push_back(static_cast<float>(scale * a->scale.back()));
    b->orientation_rad.push_back(
        static_cast<float>(a->orientation_rad.back() + angle));
  }
  for (Features* f : {a, b}) {
    f->response.assign(n, 1.0f);
    f->descriptors.assign(static_cast<std::size_t>(n) * 128, 0.0f);
  }
}

TEST(GeometricError, SimilarityTransformIsConsistent) {
  Features a, b;
  SimilarPair(40, 1.7, 0.6, &a, &b);
  for (int i = 0; i < 40; ++i) {
    for (int j = 0; j < 40; ++j) {
      if (i == j) continue;
      const double e = KvldGeometricError(a, b, {i, i}, {j, j});
      ASSERT_LT(e, 1e-4) << i << " " << j;
      ASSERT_EQ(e, KvldGeometricError(a, b, {j, j}, {i, i}));
    }
  }
  // Move one point of b by 60 px: pairs with it become inconsistent when
  // the other point is nearer than ~120 px in b.
  b.xy[0] += 60.0f;
  int inconsistent = 0, checked = 0;
  for (int j = 1; j < 40; ++j) {
    const double dx = b.xy[2 * j] - b.xy[0] + 60.0, dy = b.xy[2 * j + 1] - b.xy[1];
    if (std::hypot(dx, dy) < 100.0) {
      ++checked;
      inconsistent += KvldGeometricError(a, b, {0, 0}, {j, j}) > 0.5;
    }
  }
  EXPECT_GT(checked, 0);
  EXPECT_EQ(inconsistent, checked);
  // A wrong orientation on one side only: the other match still predicts it.
  SimilarPair(40, 1.7, 0.6, &a, &b);
  b.orientation_rad[3] += 1.0f;
  EXPECT_LT(KvldGeometricError(a, b, {3, 3}, {4, 4}), 1e-4);
  b.orientation_rad[4] += 1.0f;
  EXPECT_GT(KvldGeometricError(a, b, {3, 3}, {4, 4}), 0.5);
  EXPECT_THROW(KvldGeometricError(a, b, {0, 0}, {40, 1}), std::invalid_argument);
}

// ---- The filter on real data ------------------------------------------------

struct PairData {
  const SiftImage* a = nullptr;
  const SiftImage* b = nullptr;
  cv::Matx33d h;
  MatchList matches;
};

PairData Churchill(int k) {
  PairData d;
  d.a = LoadSift("pairs/churchill/1.png");
  d.b = LoadSift("pairs/churchill/" + std::to_string(k) + ".png");
  d.h = ReadHomography("pairs/churchill/H_1_" + std::to_string(k));
  if (d.a != nullptr && d.b != nullptr) d.matches = RatioMatch(*d.a, *d.b);
  return d;
}

class KvldChurchill : public ::testing::TestWithParam<int> {};

TEST_P(KvldChurchill, PrecisionAndRecall) {
  const PairData d = Churchill(GetParam());
  ASSERT_NE(d.a, nullptr);
  ASSERT_NE(d.b, nullptr);
  const KvldPyramid pa(d.a->view()), pb(d.b->view());
  const KvldResult r =
      KvldFilter(pa, pb, d.a->features, d.b->features, d.matches, KvldOptions());
  ASSERT_EQ(r.kept.size(), d.matches.size());
  const Quality q = Evaluate(d.h, *d.a, *d.b, d.matches, r);
  std::cout << "[ churchill 1-" << GetParam() << " ] putative " << d.matches.size()
            << ", correct " << q.correct_putative << ", kept " << q.kept
            << ", precision " << q.precision() << ", recall " << q.recall()
            << ", VLD pairs " << r.num_vlds << "\n";
  EXPECT_GT(q.correct_putative, 300);
  EXPECT_GE(q.precision(), 0.95);
  EXPECT_GE(q.recall(), 0.90);
  EXPECT_EQ(r.passes, 1);
}

TEST_P(KvldChurchill, RemovesInjectedRandomMatches) {
  const PairData d = Churchill(GetParam());
  ASSERT_NE(d.a, nullptr);
  ASSERT_NE(d.b, nullptr);
  const int putative = static_cast<int>(d.matches.size());
  const MatchList matches = InjectRandomMatches(
      d.matches, 500, d.a->features.size(), d.b->features.size(), 1234 + GetParam());
  const KvldPyramid pa(d.a->view()), pb(d.b->view());
  const KvldResult r =
      KvldFilter(pa, pb, d.a->features, d.b->features, matches, KvldOptions());
  int injected_kept = 0;
  for (int i = putative; i < static_cast<int>(matches.size()); ++i) {
    injected_kept += r.kept[i];
  }
  const Quality q = Evaluate(d.h, *d.a, *d.b, matches, r);
  std::cout << "[ churchill 1-" << GetParam() << " +500 random ] kept " << q.kept
            << ", precision " << q.precision() << ", recall " << q.recall()
            << ", injected kept " << injected_kept << "\n";
  EXPECT_LE(injected_kept, 5);  // >= 99% of 500 removed.
  EXPECT_GE(q.precision(), 0.95);
  EXPECT_GE(q.recall(), 0.90);
}

INSTANTIATE_TEST_SUITE_P(Pairs, KvldChurchill, ::testing::Values(2, 3, 4));

TEST(KvldFilter, InvariantsDeterminismAndThreads) {
  const PairData d = Churchill(3);
  ASSERT_NE(d.a, nullptr);
  ASSERT_NE(d.b, nullptr);
  const MatchList matches = InjectRandomMatches(
      d.matches, 200, d.a->features.size(), d.b->features.size(), 99);
  const KvldPyramid pa(d.a->view(), 1), pb(d.b->view(), 2);
  KvldOptions options;
  options.num_threads = 1;
  const KvldResult r1 = KvldFilter(pa, pb, d.a->features, d.b->features, matches, options);
  const KvldResult again = KvldFilter(pa, pb, d.a->features, d.b->features, matches, options);
  ExpectSameResult(r1, again);
  options.num_threads = 2;
  const KvldResult r2 = KvldFilter(pa, pb, d.a->features, d.b->features, matches, options);
  ExpectSameResult(r1, r2);
  options.num_threads = 5;  // More threads than cores.
  ExpectSameResult(r1, KvldFilter(pa, pb, d.a->features, d.b->features, matches, options));
  // Pyramids do not depend on their thread count either.
  const KvldPyramid pa2(d.a->view(), 2);
  for (int k = 0; k < pa.num_levels(); ++k) {
    ASSERT_EQ(pa.level(k).magnitude, pa2.level(k).magnitude);
    ASSERT_EQ(pa.level(k).angle_bins, pa2.level(k).angle_bins);
  }

  const int n = static_cast<int>(matches.size());
  ASSERT_EQ(static_cast<int>(r1.kept.size()), n);
  ASSERT_EQ(static_cast<int>(r1.consistent_neighbours.size()), n);
  ASSERT_EQ(static_cast<int>(r1.score.size()), n);
  std::vector<int> used_a(d.a->features.size(), 0), used_b(d.b->features.size(), 0);
  for (int i = 0; i < n; ++i) {
    ASSERT_TRUE(r1.kept[i] == 0 || r1.kept[i] == 1);
    if (r1.kept[i]) {
      EXPECT_GE(r1.consistent_neighbours[i], r1.k_used);
      EXPECT_LE(r1.consistent_neighbours[i], options.max_connection);
      EXPECT_TRUE(std::isfinite(r1.score[i]));
      EXPECT_GE(r1.score[i], 0.0);
      ++used_a[matches[i].first];
      ++used_b[matches[i].second];
    } else {
      EXPECT_TRUE(std::isnan(r1.score[i]));
    }
  }
  // One-to-one: the conflict step keeps one match per keypoint.
  EXPECT_LE(*std::max_element(used_a.begin(), used_a.end()), 1);
  EXPECT_LE(*std::max_element(used_b.begin(), used_b.end()), 1);
  EXPECT_EQ(r1.passes, 1);
  EXPECT_EQ(r1.k_used, 3);
  EXPECT_DOUBLE_EQ(r1.inlier_rate_used, 0.04);
  EXPECT_GT(r1.num_vlds, 0);

  // Counting every neighbour up to max_connection keeps the same set.
  options.count_all_neighbours = true;
  const KvldResult all = KvldFilter(pa, pb, d.a->features, d.b->features, matches, options);
  EXPECT_EQ(all.kept, r1.kept);
  EXPECT_GT(all.num_vlds, r1.num_vlds);
  for (int i = 0; i < n; ++i) {
    EXPECT_GE(all.consistent_neighbours[i], std::min(r1.consistent_neighbours[i], 20));
  }
}

TEST(KvldFilter, SwappingTheImagesKeepsNearlyTheSameMatches) {
  for (int k : {2, 3, 4}) {
    const PairData d = Churchill(k);
    ASSERT_NE(d.a, nullptr);
    ASSERT_NE(d.b, nullptr);
    const KvldPyramid pa(d.a->view()), pb(d.b->view());
    const KvldResult forward =
        KvldFilter(pa, pb, d.a->features, d.b->features, d.matches, KvldOptions());
    MatchList swapped;
    for (const auto& [i, j] : d.matches) swapped.emplace_back(j, i);
    const KvldResult backward =
        KvldFilter(pb, pa, d.b->features, d.a->features, swapped, KvldOptions());
    int both = 0, either = 0;
    for (std::size_t i = 0; i < d.matches.size(); ++i) {
      both += forward.kept[i] && backward.kept[i];
      either += forward.kept[i] || backward.kept[i];
    }
    ASSERT_GT(either, 0);
    EXPECT_GE(double(both) / either, 0.95) << "1-" << k;
  }
}

TEST(KvldFilter, AcePairKeepsAPlausibleSet) {
  const SiftImage* a = LoadSift("pairs/ace/Ace_0.png");
  const SiftImage* b = LoadSift("pairs/ace/Ace_1.png");
  ASSERT_NE(a, nullptr);
  ASSERT_NE(b, nullptr);
  const MatchList matches = RatioMatch(*a, *b);
  const KvldPyramid pa(a->view()), pb(b->view());
  const KvldResult r = KvldFilter(pa, pb, a->features, b->features, matches, KvldOptions());
  std::cout << "[ ace ] keypoints " << a->features.size() << " / " << b->features.size()
            << ", putative " << matches.size() << ", kept " << r.num_kept()
            << ", VLD pairs " << r.num_vlds << "\n";
  EXPECT_GT(matches.size(), 200u);
  // Most of this pair's ratio matches are right (openMVG's sample keeps 84%).
  EXPECT_GE(r.num_kept(), static_cast<int>(0.6 * matches.size()));
  EXPECT_LE(r.num_kept(), static_cast<int>(0.95 * matches.size()));
  EXPECT_EQ(r.passes, 1);
}

TEST(KvldFilter, RecoversAWarpedCopy) {
  // Synthetic ground truth: churchill 1 rotated by 35 deg and scaled by 0.7.
  const SiftImage* a = LoadSift("pairs/churchill/1.png");
  ASSERT_NE(a, nullptr);
  const cv::Point2f centre(a->grey.cols / 2.0f, a->grey.rows / 2.0f);
  const cv::Mat affine = cv::getRotationMatrix2D(centre, 35.0, 0.7);
  cv::Mat warped;
  cv::warpAffine(a->grey, warped, affine, a->grey.size(), cv::INTER_LINEAR);
  const SiftImage b = Sift(warped);
  const MatchList matches = RatioMatch(*a, b);
  cv::Matx33d h = cv::Matx33d::eye();
  for (int r = 0; r < 2; ++r) {
    for (int c = 0; c < 3; ++c) h(r, c) = affine.at<double>(r, c);
  }
  const KvldPyramid pa(a->view()), pb(b.view());
  const KvldResult result = KvldFilter(pa, pb, a->features, b.features, matches, KvldOptions());
  const Quality q = Evaluate(h, *a, b, matches, result);
  EXPECT_GT(q.correct_putative, 300);
  EXPECT_GE(q.precision(), 0.95);
  EXPECT_GE(q.recall(), 0.90);
}

TEST(KvldFilter, RetriesWithHalvedRateAndKTwo) {
  // Only random matches: nothing survives, so the filter reruns 4 times.
  const PairData d = Churchill(2);
  ASSERT_NE(d.a, nullptr);
  ASSERT_NE(d.b, nullptr);
  const MatchList random = InjectRandomMatches({}, 300, d.a->features.size(),
                                               d.b->features.size(), 5);
  const KvldPyramid pa(d.a->view()), pb(d.b->view());
  KvldResult r = KvldFilter(pa, pb, d.a->features, d.b->features, random, KvldOptions());
  EXPECT_EQ(r.passes, 5);
  EXPECT_DOUBLE_EQ(r.inlier_rate_used, 0.04 / 16);
  EXPECT_EQ(r.k_used, 2);
  EXPECT_LE(r.num_kept(), 3);
  KvldOptions once;
  once.retry = false;
  r = KvldFilter(pa, pb, d.a->features, d.b->features, random, once);
  EXPECT_EQ(r.passes, 1);
  EXPECT_EQ(r.k_used, 3);
  once.retry = true;
  once.max_retries = 1;
  r = KvldFilter(pa, pb, d.a->features, d.b->features, random, once);
  EXPECT_EQ(r.passes, 2);
  EXPECT_DOUBLE_EQ(r.inlier_rate_used, 0.02);
}

TEST(KvldFilter, PhotometricOnlyAndNonUniqueModesRun) {
  const PairData d = Churchill(2);
  ASSERT_NE(d.a, nullptr);
  ASSERT_NE(d.b, nullptr);
  const KvldPyramid pa(d.a->view()), pb(d.b->view());
  KvldOptions options;
  options.geometric_verification = false;
  const KvldResult r = KvldFilter(pa, pb, d.a->features, d.b->features, d.matches, options);
  const Quality q = Evaluate(d.h, *d.a, *d.b, d.matches, r);
  EXPECT_GE(q.precision(), 0.9);
  EXPECT_GE(q.recall(), 0.8);
  for (std::size_t i = 0; i < r.kept.size(); ++i) {
    if (r.kept[i]) {
      EXPECT_LT(r.score[i], options.vld_threshold);  // Mean VLD distance.
    }
  }
  options = KvldOptions();
  options.unique_match = false;
  const KvldResult u = KvldFilter(pa, pb, d.a->features, d.b->features, d.matches, options);
  EXPECT_GE(u.num_kept(), KvldFilter(pa, pb, d.a->features, d.b->features, d.matches,
                                     KvldOptions()).num_kept());
}

// ---- Bad and edge inputs -------------------------------------------------------

TEST(KvldFilter, BadInputsThrowNamingTheArgument) {
  const PairData d = Churchill(2);
  ASSERT_NE(d.a, nullptr);
  ASSERT_NE(d.b, nullptr);
  const KvldPyramid pa(d.a->view()), pb(d.b->view());
  const Features& fa = d.a->features;
  const Features& fb = d.b->features;
  const MatchList good(d.matches.begin(), d.matches.begin() + 50);
  const auto run = [&](const Features& a, const Features& b, const MatchList& m,
                       const KvldOptions& o) { KvldFilter(pa, pb, a, b, m, o); };
  MatchList bad = good;
  bad[7] = {fa.size(), 0};
  EXPECT_TRUE(ThrowsInvalidArgumentWith([&] { run(fa, fb, bad, {}); }, "matches[7]"));
  bad[7] = {-1, 0};
  EXPECT_TRUE(ThrowsInvalidArgumentWith([&] { run(fa, fb, bad, {}); }, "matches[7]"));
  bad[7] = {0, fb.size()};
  EXPECT_TRUE(ThrowsInvalidArgumentWith([&] { run(fa, fb, bad, {}); }, "out of range"));
  // Matches into empty features.
  EXPECT_TRUE(ThrowsInvalidArgumentWith([&] { run(Features(), fb, good, {}); },
                                        "out of range"));
  // Features failing Check.
  Features broken = fa;
  broken.xy.pop_back();
  EXPECT_TRUE(ThrowsInvalidArgumentWith([&] { run(broken, fb, good, {}); }, "a is invalid"));
  broken = fb;
  broken.orientation_rad[3] = NAN;
  EXPECT_TRUE(ThrowsInvalidArgumentWith([&] { run(fa, broken, good, {}); }, "b is invalid"));
  // Keypoints outside their image (features of another, larger image).
  broken = fb;
  broken.xy[2 * 5] = static_cast<float>(pb.width()) + 3.0f;
  EXPECT_TRUE(ThrowsInvalidArgumentWith([&] { run(fa, broken, good, {}); }, "outside image_b"));
  broken = fa;
  broken.xy[2 * 9 + 1] = -2.0f;
  EXPECT_TRUE(ThrowsInvalidArgumentWith([&] { run(broken, fb, good, {}); }, "outside image_a"));
  const SiftImage* ace = LoadSift("pairs/ace/Ace_0.png");
  ASSERT_NE(ace, nullptr);
  const KvldPyramid small(ace->view());
  EXPECT_TRUE(ThrowsInvalidArgumentWith(
      [&] { KvldFilter(small, pb, fa, fb, good, {}); }, "image_a"));
  broken = fa;
  broken.scale[2] = 0.0f;
  EXPECT_TRUE(ThrowsInvalidArgumentWith([&] { run(broken, fb, good, {}); }, "scale"));
  KvldOptions options;
  options.inlier_rate = -1.0;
  EXPECT_TRUE(ThrowsInvalidArgumentWith([&] { run(fa, fb, good, options); }, "options"));
  // No matches: an empty result, not an error.
  const KvldResult empty = KvldFilter(pa, pb, fa, fb, {}, KvldOptions());
  EXPECT_TRUE(empty.kept.empty());
  EXPECT_TRUE(empty.score.empty());
  EXPECT_EQ(empty.passes, 0);
  EXPECT_EQ(empty.num_vlds, 0);
  EXPECT_EQ(KvldFilter(pa, pb, Features(), Features(), {}, KvldOptions()).num_kept(), 0);
}

TEST(KvldFilter, DegenerateMatchSetsAreSafe) {
  const cv::Mat grey = Texture(200, 150, 8);
  const KvldPyramid p(ImageView<std::uint8_t>::Packed(grey.data, grey.rows, grey.cols, 1));
  // Keypoints on the corners and edges, duplicates, and a single match.
  Features f;
  const float pts[][2] = {{-0.5f, -0.5f}, {199.5f, 149.5f}, {0, 149}, {199, 0},
                          {100, 75},      {100, 75},        {0, 75},  {199.5f, 75},
                          {50, -0.5f},    {150, 149.5f},    {60, 60}, {140, 90}};
  for (const auto& q : pts) {
    f.xy.push_back(q[0]);
    f.xy.push_back(q[1]);
    f.scale.push_back(2.0f);
    f.orientation_rad.push_back(0.3f);
  }
  f.response.assign(f.scale.size(), 1.0f);
  f.descriptors.assign(f.scale.size() * 128, 0.0f);
  const int n = f.size();
  MatchList all, one = {{4, 4}}, duplicates;
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) all.emplace_back(i, j);
    duplicates.emplace_back(i, i);
    duplicates.emplace_back(i, i);
  }
  for (const MatchList* m : {&all, &one, &duplicates}) {
    KvldOptions options;
    options.count_all_neighbours = m == &all;
    const KvldResult r = KvldFilter(p, p, f, f, *m, options);
    EXPECT_EQ(r.kept.size(), m->size());
  }
  // Identity matches of a textured image are consistent with each other.
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  cv::SIFT::create()->detectAndCompute(grey, cv::noArray(), keypoints, descriptors);
  const Features g = FeaturesFromKeypoints(keypoints, descriptors);
  MatchList identity;
  for (int i = 0; i < g.size(); ++i) identity.emplace_back(i, i);
  const KvldResult r = KvldFilter(p, p, g, g, identity, KvldOptions());
  EXPECT_GE(r.num_kept(), static_cast<int>(0.8 * identity.size()));
}

// Random keypoints (borders included), random matches and random options:
// results stay well formed.
void RandomInputsRound(unsigned seed, int rounds) {
  const cv::Mat grey_a = Texture(173, 121, seed), grey_b = Texture(90, 160, seed + 1);
  const KvldPyramid pa(ImageView<std::uint8_t>::Packed(grey_a.data, grey_a.rows, grey_a.cols, 1));
  const KvldPyramid pb(ImageView<std::uint8_t>::Packed(grey_b.data, grey_b.rows, grey_b.cols, 1));
  std::mt19937 rng(seed);
  const auto random_features = [&](int n, int w, int h) {
    Features f;
    std::uniform_real_distribution<float> ux(-0.5f, w - 0.5f), uy(-0.5f, h - 0.5f);
    std::uniform_real_distribution<float> us(0.1f, 30.0f), uo(-10.0f, 10.0f);
    for (int i = 0; i < n; ++i) {
      const int snap = rng() % 6;  // Some on the border, some duplicated.
      float x = ux(rng), y = uy(rng);
      if (snap == 0) x = -0.5f;
      if (snap == 1) y = h - 0.5f;
      if (snap == 2 && i > 0) {
        x = f.xy[0];
        y = f.xy[1];
      }
      f.xy.push_back(x);
      f.xy.push_back(y);
      f.scale.push_back(us(rng));
      f.orientation_rad.push_back(uo(rng));
    }
    f.response.assign(n, 1.0f);
    f.descriptors.assign(static_cast<std::size_t>(n) * 128, 0.0f);
    return f;
  };
  for (int round = 0; round < rounds; ++round) {
    const Features a = random_features(1 + rng() % 80, 173, 121);
    const Features b = random_features(1 + rng() % 80, 90, 160);
    MatchList matches;
    const int n = rng() % 200;
    for (int i = 0; i < n; ++i) matches.emplace_back(rng() % a.size(), rng() % b.size());
    KvldOptions o;
    o.k = 1 + rng() % 4;
    o.max_connection = o.k + rng() % 6;
    o.inlier_rate = std::uniform_real_distribution<double>(0.001, 1.0)(rng);
    o.min_dist_px = rng() % 3 == 0 ? 0.0 : 10.0;
    o.geometric_threshold = rng() % 2 ? 0.5 : 5.0;
    o.vld_threshold = rng() % 2 ? 0.35 : 2.0;
    o.geometric_verification = rng() % 4 != 0;
    o.unique_match = rng() % 4 != 0;
    o.count_all_neighbours = rng() % 2;
    o.num_threads = 1 + rng() % 2;
    const KvldResult r = KvldFilter(pa, pb, a, b, matches, o);
    ASSERT_EQ(r.kept.size(), matches.size());
    ASSERT_EQ(r.consistent_neighbours.size(), matches.size());
    for (std::size_t i = 0; i < matches.size(); ++i) {
      if (r.kept[i]) {
        ASSERT_GE(r.consistent_neighbours[i], r.k_used);
        ASSERT_LE(r.consistent_neighbours[i], o.max_connection);
      }
    }
    if (!matches.empty()) {
      ASSERT_GE(r.passes, 1);
      ASSERT_LE(r.passes, o.max_retries + 1);
    }
  }
}

TEST(KvldFilter, RandomInputsStayWellFormed) { RandomInputsRound(21, 60); }

}  // namespace
}  // namespace gsvloc
