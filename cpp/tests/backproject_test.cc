#include "gsvloc/backproject.h"

#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <stdexcept>
#include <utility>
#include <vector>

#include <Eigen/Dense>
#include <gtest/gtest.h>

namespace gsvloc {
namespace {

constexpr double kDeg = M_PI / 180.0;

// A float panorama whose pixels hold their own direction: channel 0 is
// cos(azimuth), channel 1 sin(azimuth), channel 2 the row coordinate v.
std::vector<float> DirectionPano(int width, int height,
                                 double pano_heading_deg) {
  std::vector<float> pano(static_cast<size_t>(width) * height * 3);
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const Eigen::Vector3d d = EnuDirectionFromPanoPixel(
          Eigen::Vector2d(u, v), width, height, pano_heading_deg);
      const double az = std::atan2(d.x(), d.y());
      float* p = &pano[(static_cast<size_t>(v) * width + u) * 3];
      p[0] = static_cast<float>(std::cos(az));
      p[1] = static_cast<float>(std::sin(az));
      p[2] = static_cast<float>(v);
    }
  }
  return pano;
}

TEST(EnuFromVirtualCam, IsARotationWithTheDocumentedAxes) {
  const Eigen::Matrix3d m = EnuFromVirtualCam(0.0, 0.0, 0.0);
  EXPECT_TRUE(m.col(0).isApprox(Eigen::Vector3d(1, 0, 0)));   // right = east
  EXPECT_TRUE(m.col(1).isApprox(Eigen::Vector3d(0, 0, -1)));  // down
  EXPECT_TRUE(m.col(2).isApprox(Eigen::Vector3d(0, 1, 0)));   // forward = N

  for (const double h : {-170.0, 0.0, 33.0, 90.0, 271.0}) {
    for (const double p : {-60.0, 0.0, 20.0}) {
      for (const double r : {-30.0, 0.0, 12.0}) {
        const Eigen::Matrix3d R = EnuFromVirtualCam(h, p, r);
        EXPECT_TRUE((R.transpose() * R).isIdentity(1e-12));
        EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
        // Roll turns about the optical axis: forward is unchanged.
        EXPECT_NEAR(R.col(2).x(), std::sin(h * kDeg) * std::cos(p * kDeg),
                    1e-12);
        EXPECT_NEAR(R.col(2).z(), std::sin(p * kDeg), 1e-12);
      }
    }
  }
  // Heading 90 looks east, its right is south.
  const Eigen::Matrix3d east = EnuFromVirtualCam(90.0, 0.0, 0.0);
  EXPECT_TRUE(east.col(2).isApprox(Eigen::Vector3d(1, 0, 0)));
  EXPECT_TRUE(east.col(0).isApprox(Eigen::Vector3d(0, -1, 0)));
}

TEST(PanoPixel, MatchesTheDocumentedFormula) {
  const int w = 2000, h = 1000;
  // North at heading 0 lands at the centre column.
  Eigen::Vector2d uv = PanoPixelFromEnuDirection({0, 1, 0}, w, h, 0.0);
  EXPECT_NEAR(uv.x(), 999.5, 1e-9);
  EXPECT_NEAR(uv.y(), 499.5, 1e-9);
  // East is a quarter turn clockwise: 3/4 of the width.
  uv = PanoPixelFromEnuDirection({1, 0, 0}, w, h, 0.0);
  EXPECT_NEAR(uv.x(), 1499.5, 1e-9);
  // Zenith is row -0.5, nadir row H - 0.5.
  EXPECT_NEAR(PanoPixelFromEnuDirection({0, 0, 1}, w, h, 0.0).y(), -0.5, 1e-9);
  EXPECT_NEAR(PanoPixelFromEnuDirection({0, 0, -1}, w, h, 0.0).y(), 999.5,
              1e-9);
  // With the panorama's centre at heading 90, east is the centre column.
  EXPECT_NEAR(PanoPixelFromEnuDirection({1, 0, 0}, w, h, 90.0).x(), 999.5,
              1e-9);
  // South (azimuth 180) wraps to -180: u = -0.5.
  EXPECT_NEAR(PanoPixelFromEnuDirection({0, -1, 0}, w, h, 0.0).x(), -0.5,
              1e-9);
}

TEST(PanoPixel, RoundTrips) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  for (int i = 0; i < 1000; ++i) {
    const int w = 4096, h = 2048;
    const double heading = 720.0 * u01(rng) - 360.0;
    const Eigen::Vector2d uv(u01(rng) * w - 0.5, 0.5 + u01(rng) * (h - 2.0));
    const Eigen::Vector3d d = EnuDirectionFromPanoPixel(uv, w, h, heading);
    EXPECT_NEAR(d.norm(), 1.0, 1e-12);
    const Eigen::Vector2d back = PanoPixelFromEnuDirection(d, w, h, heading);
    EXPECT_NEAR(back.y(), uv.y(), 1e-7);
    double du = std::fmod(back.x() - uv.x() + 1.5 * w, w) - 0.5 * w;
    EXPECT_NEAR(du, 0.0, 1e-7);
  }
}

// Every output pixel must show the panorama content of its own ray: the
// panorama holds its own direction, so the check is independent of the
// kernel's arithmetic.
TEST(Backproject, EveryPixelSeesItsRay) {
  const int pw = 2048, ph = 1024;
  const double pano_heading = 37.0;
  const std::vector<float> pano = DirectionPano(pw, ph, pano_heading);
  const auto view = ImageView<float>::Packed(pano.data(), ph, pw, 3);
  const Camera camera = Camera::FromFov(100.0, 320, 240);

  for (const auto& pose : std::vector<Eigen::Vector3d>{
           {0, 0, 0}, {180, 10, 0}, {-123.4, -35, 20}, {400, 50, -45}}) {
    BackprojectOptions options;
    options.heading_deg = pose.x();
    options.pitch_deg = pose.y();
    options.roll_deg = pose.z();
    options.pano_heading_deg = pano_heading;
    std::vector<float> out(camera.width * camera.height * 3);
    Backproject(view, camera, options, out.data());

    const Eigen::Matrix3d enu_from_cam =
        EnuFromVirtualCam(pose.x(), pose.y(), pose.z());
    double max_az_err = 0.0, max_v_err = 0.0;
    for (int y = 0; y < camera.height; ++y) {
      for (int x = 0; x < camera.width; ++x) {
        const Eigen::Vector3d ray((x - camera.cx) / camera.fx,
                                  (y - camera.cy) / camera.fy, 1.0);
        const Eigen::Vector3d d = enu_from_cam * ray;
        const Eigen::Vector2d uv =
            PanoPixelFromEnuDirection(d, pw, ph, pano_heading);
        const float* o = &out[(y * camera.width + x) * 3];
        const double az = std::atan2(d.x(), d.y());
        // Azimuth error as an arc on the sphere: near the poles azimuth is
        // ill-conditioned and only its cos(elevation)-scaled error matters.
        const double cos_el = std::hypot(d.x(), d.y()) / d.norm();
        const double az_err = cos_el * std::abs(std::remainder(
            std::atan2(o[1], o[0]) - az, 2.0 * M_PI));
        max_az_err = std::max(max_az_err, az_err);
        if (uv.y() > 0.0 && uv.y() < ph - 1.0) {  // away from the clamp
          max_v_err = std::max(max_v_err, std::abs(o[2] - uv.y()));
        }
      }
    }
    // Interpolating cos/sin over one pixel (0.18 deg) errs by ~1e-6 rad.
    EXPECT_LT(max_az_err / kDeg, 1e-3) << pose.transpose();
    EXPECT_LT(max_v_err, 2e-3) << pose.transpose();
  }
}

TEST(Backproject, ThreadCountDoesNotChangeTheResult) {
  const int pw = 512, ph = 256;
  std::vector<std::uint8_t> pano(pw * ph * 4);
  std::mt19937 rng(3);
  for (auto& p : pano) p = static_cast<std::uint8_t>(rng() & 0xff);
  const auto view = ImageView<std::uint8_t>::Packed(pano.data(), ph, pw, 4);
  const Camera camera = Camera::FromFov(75.0, 211, 97);
  BackprojectOptions options;
  options.heading_deg = 12.0;
  options.pitch_deg = -4.0;
  options.num_threads = 1;
  std::vector<std::uint8_t> one(camera.width * camera.height * 4);
  std::vector<std::uint8_t> two(one.size());
  Backproject(view, camera, options, one.data());
  options.num_threads = 2;
  Backproject(view, camera, options, two.data());
  EXPECT_EQ(one, two);
}

TEST(Backproject, StridedViewEqualsPackedCopy) {
  const int pw = 300, ph = 150;
  std::vector<float> pano(pw * ph * 3);
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> dist(0.0f, 1.0f);
  for (auto& p : pano) p = dist(rng);
  // The same image mirrored left-right and with channels reversed, as a
  // strided view over `pano` and as a packed copy.
  ImageView<float> strided;
  strided.data = pano.data() + (pw - 1) * 3 + 2;
  strided.height = ph;
  strided.width = pw;
  strided.channels = 3;
  strided.row_stride = pw * 3;
  strided.col_stride = -3;
  strided.channel_stride = -1;
  std::vector<float> copy(pano.size());
  for (int v = 0; v < ph; ++v) {
    for (int u = 0; u < pw; ++u) {
      for (int c = 0; c < 3; ++c) {
        copy[(v * pw + u) * 3 + c] = pano[(v * pw + (pw - 1 - u)) * 3 + 2 - c];
      }
    }
  }
  const Camera camera = Camera::FromFov(60.0, 64, 48);
  BackprojectOptions options;
  options.heading_deg = 170.0;  // across the seam
  std::vector<float> a(64 * 48 * 3), b(a.size());
  Backproject(strided, camera, options, a.data());
  Backproject(ImageView<float>::Packed(copy.data(), ph, pw, 3), camera,
              options, b.data());
  EXPECT_EQ(a, b);
}

// The SIMD kernels read 8 bytes at a time where that stays inside the
// panorama; tiny panoramas and views of the last row and the seam exercise
// their edges (run under AddressSanitizer to check the reads).
TEST(Backproject, KernelsAgree) {
  std::mt19937 rng(11);
  const std::vector<BackprojectKernel> kernels = {
      BackprojectKernel::kPortable, BackprojectKernel::kSse2,
      BackprojectKernel::kAvx2};
  for (const int channels : {3, 4}) {
    for (const auto& size : std::vector<std::pair<int, int>>{
             {4, 2}, {5, 3}, {64, 32}, {1001, 500}}) {
      const int pw = size.first, ph = size.second;
      std::vector<std::uint8_t> pano(static_cast<size_t>(pw) * ph * channels);
      for (auto& p : pano) p = static_cast<std::uint8_t>(rng() & 0xff);
      const auto view =
          ImageView<std::uint8_t>::Packed(pano.data(), ph, pw, channels);
      const Camera camera = Camera::FromFov(100.0, 97, 61);
      for (const auto& pose : std::vector<Eigen::Vector3d>{
               {0, 0, 0}, {180, -89.9, 0}, {179, -60, 10}, {-90, 89, 0}}) {
        BackprojectOptions options;
        options.heading_deg = pose.x();
        options.pitch_deg = pose.y();
        options.roll_deg = pose.z();
        std::vector<std::vector<std::uint8_t>> outs;
        for (const BackprojectKernel kernel : kernels) {
          if (!KernelSupported(kernel)) continue;
          options.kernel = kernel;
          outs.emplace_back(
              static_cast<size_t>(camera.width) * camera.height * channels);
          Backproject(view, camera, options, outs.back().data());
        }
        ASSERT_GE(outs.size(), 1u);
        for (size_t k = 1; k < outs.size(); ++k) {
          int differ = 0;
          for (size_t i = 0; i < outs[0].size(); ++i) {
            const int d = std::abs(int{outs[0][i]} - int{outs[k][i]});
            ASSERT_LE(d, 1) << "kernel " << k << " pixel " << i;
            differ += d != 0;
          }
          EXPECT_LT(differ, static_cast<int>(outs[0].size() / 500 + 1))
              << "kernel " << k << " pano " << pw << "x" << ph;
        }
      }
    }
  }
}

TEST(Backproject, RejectsBadInput) {
  std::vector<std::uint8_t> pano(16 * 8 * 2);
  const Camera camera = Camera::FromFov(60.0, 8, 8);
  std::vector<std::uint8_t> out(8 * 8 * 4);
  BackprojectOptions options;
  // Two channels.
  EXPECT_THROW(Backproject(ImageView<std::uint8_t>::Packed(pano.data(), 8, 16, 2),
                           camera, options, out.data()),
               std::invalid_argument);
  // Empty.
  EXPECT_THROW(Backproject(ImageView<std::uint8_t>::Packed(pano.data(), 0, 16, 1),
                           camera, options, out.data()),
               std::invalid_argument);
  const auto good = ImageView<std::uint8_t>::Packed(pano.data(), 8, 16, 1);
  // Non-finite angle.
  options.pitch_deg = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(options.Check(nullptr));
  EXPECT_THROW(Backproject(good, camera, options, out.data()),
               std::invalid_argument);
  options.pitch_deg = 0.0;
  options.num_threads = -1;
  EXPECT_THROW(Backproject(good, camera, options, out.data()),
               std::invalid_argument);
  options.num_threads = 0;
  if (!KernelSupported(BackprojectKernel::kAvx2)) {
    options.kernel = BackprojectKernel::kAvx2;
    EXPECT_FALSE(options.Check(nullptr));
    options.kernel = BackprojectKernel::kAuto;
  }
  // Invalid camera.
  Camera bad = camera;
  bad.fx = -1.0;
  EXPECT_THROW(Backproject(good, bad, options, out.data()),
               std::invalid_argument);
  // Null output.
  EXPECT_THROW(Backproject(good, camera, options, nullptr),
               std::invalid_argument);
  // The good call works.
  EXPECT_NO_THROW(Backproject(good, camera, options, out.data()));
}

}  // namespace
}  // namespace gsvloc
