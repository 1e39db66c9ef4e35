#include "gsvloc/bundle.h"

#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include <gtest/gtest.h>

#include "gsvloc/render.h"

namespace gsvloc {
namespace {

PanoPose Pose(double heading_deg, const Eigen::Vector3d& center) {
  PanoPose pose;
  pose.enu_from_pano = Eigen::Quaterniond(EnuFromPano(heading_deg, 0.0, 0.0));
  pose.center_enu = center;
  return pose;
}

Eigen::Vector3d Bearing(const PanoPose& pose, const Eigen::Vector3d& point) {
  return pose.enu_from_pano.conjugate() * (point - pose.center_enu).normalized();
}

TEST(AngularResidual, NormIsTheAngle) {
  const Eigen::Vector3d bearing = Eigen::Vector3d(0.3, -0.5, 0.8).normalized();
  const auto tangent = TangentBasis(bearing);
  EXPECT_NEAR(tangent.col(0).dot(bearing), 0.0, 1e-12);
  EXPECT_NEAR(tangent.col(1).dot(bearing), 0.0, 1e-12);
  EXPECT_NEAR(tangent.col(0).dot(tangent.col(1)), 0.0, 1e-12);
  for (const double angle : {0.0, 1e-6, 0.01, 0.5, 2.0, 3.1}) {
    const Eigen::Vector3d direction =
        Eigen::AngleAxisd(angle, tangent.col(1)) * bearing * 7.0;  // any length
    double r[2];
    AngularResidual<double>(direction, bearing, tangent, r);
    EXPECT_NEAR(std::hypot(r[0], r[1]), angle, 1e-9) << angle;
  }
}

TEST(Triangulation, RecoversThePointFromExactBearings) {
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 50; ++trial) {
    const Eigen::Vector3d point(20 * u(rng), 30 + 10 * u(rng), 5 + 4 * u(rng));
    std::vector<PanoPose> poses;
    std::vector<Eigen::Vector3d> bearings;
    for (int i = 0; i < 3; ++i) {
      poses.push_back(Pose(360 * u(rng), Eigen::Vector3d(3 * u(rng), 10.0 * i, 2.5)));
      bearings.push_back(Bearing(poses.back(), point));
    }
    const Triangulation t = TriangulateFromPanoramas(poses, bearings, TriangulationOptions());
    ASSERT_EQ(t.status, TriangulationStatus::kOk) << ToString(t.status);
    EXPECT_LT((t.point_enu - point).norm(), 1e-6);
    EXPECT_LT(t.rms_angle_rad, 1e-8);
  }
}

TEST(Triangulation, NoisyBearingsGiveABoundedError) {
  std::mt19937 rng(9);
  std::normal_distribution<double> noise(0.0, 1e-3);  // 0.057 deg
  const Eigen::Vector3d point(8.0, 25.0, 6.0);
  std::vector<PanoPose> poses;
  std::vector<Eigen::Vector3d> bearings;
  for (int i = 0; i < 4; ++i) {
    poses.push_back(Pose(10.0 * i, Eigen::Vector3d(0.0, 10.0 * i, 2.5)));
    const Eigen::Vector3d b = Bearing(poses.back(), point);
    bearings.push_back((b + Eigen::Vector3d(noise(rng), noise(rng), noise(rng))).normalized());
  }
  const Triangulation t = TriangulateFromPanoramas(poses, bearings, TriangulationOptions());
  ASSERT_EQ(t.status, TriangulationStatus::kOk);
  // About range * noise / sin(parallax): well under a metre here.
  EXPECT_LT((t.point_enu - point).norm(), 0.5);
  EXPECT_GT(t.rms_angle_rad, 1e-4);
  EXPECT_LT(t.rms_angle_rad, 5e-3);
}

TEST(Triangulation, BadGeometryIsAStatus) {
  const Eigen::Vector3d point(0.0, 500.0, 2.5);
  std::vector<PanoPose> poses = {Pose(0, {0, 0, 2.5}), Pose(0, {0.01, 0, 2.5})};
  std::vector<Eigen::Vector3d> bearings = {Bearing(poses[0], point), Bearing(poses[1], point)};
  EXPECT_EQ(TriangulateFromPanoramas(poses, bearings, TriangulationOptions()).status,
            TriangulationStatus::kLowParallax);
  EXPECT_EQ(TriangulateFromPanoramas({poses[0]}, {bearings[0]}, TriangulationOptions()).status,
            TriangulationStatus::kTooFewRays);
  // Two rays that meet only behind both panoramas.
  poses = {Pose(0, {-5, 0, 2.5}), Pose(0, {5, 0, 2.5})};
  bearings = {Eigen::Vector3d(-1, 1, 0).normalized(), Eigen::Vector3d(1, 1, 0).normalized()};
  EXPECT_EQ(TriangulateFromPanoramas(poses, bearings, TriangulationOptions()).status,
            TriangulationStatus::kBehind);
}

TEST(Triangulation, RejectsBadInput) {
  std::vector<PanoPose> poses = {Pose(0, {0, 0, 0}), Pose(0, {1, 0, 0})};
  std::vector<Eigen::Vector3d> bearings = {Eigen::Vector3d::UnitY()};
  EXPECT_THROW(TriangulateFromPanoramas(poses, bearings, TriangulationOptions()), std::invalid_argument);
  bearings.push_back(Eigen::Vector3d(0, 2, 0));  // not unit
  EXPECT_THROW(TriangulateFromPanoramas(poses, bearings, TriangulationOptions()), std::invalid_argument);
  bearings[1] = Eigen::Vector3d::UnitY();
  poses[1].center_enu.x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(TriangulateFromPanoramas(poses, bearings, TriangulationOptions()), std::invalid_argument);
  TriangulationOptions bad;
  bad.min_parallax_deg = -1;
  EXPECT_FALSE(bad.Check(nullptr));
}

// Synthetic scene: a camera looking north from 1.3 m over points on facades.
struct PnpScene {
  Camera camera = Camera::FromFov(60.0, 640, 480);
  Eigen::Matrix3d enu_from_cam = Eigen::Matrix3d::Identity();
  Eigen::Vector3d center{250.0, -1200.0, 1.3};
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector2d> pixels;
};

PnpScene MakePnpScene(int n, double outlier_fraction, unsigned seed) {
  PnpScene s;
  s.enu_from_cam = EnuFromVirtualCam(12.0, -2.0, 1.0);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.5);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d ray((320 + 300 * u(rng) - s.camera.cx) / s.camera.fx,
                              (240 + 220 * u(rng) - s.camera.cy) / s.camera.fy, 1.0);
    const Eigen::Vector3d p = s.center + s.enu_from_cam * ray * (8.0 + 20.0 * (u(rng) + 1.0));
    const Eigen::Vector3d pc = s.enu_from_cam.transpose() * (p - s.center);
    Eigen::Vector2d px(s.camera.fx * pc.x() / pc.z() + s.camera.cx, s.camera.fy * pc.y() / pc.z() + s.camera.cy);
    if (i < outlier_fraction * n) px = Eigen::Vector2d(320 + 300 * u(rng), 240 + 220 * u(rng));
    else px += Eigen::Vector2d(noise(rng), noise(rng));
    s.points.push_back(p);
    s.pixels.push_back(px);
  }
  return s;
}

TEST(Pnp, RecoversThePoseDespiteOutliers) {
  const PnpScene s = MakePnpScene(200, 0.3, 1);
  const PnpResult r = EstimateCameraPose(s.points, s.pixels, s.camera, PnpOptions());
  ASSERT_EQ(r.status, PnpStatus::kOk) << ToString(r.status);
  EXPECT_LT((r.center_enu - s.center).norm(), 0.1);
  const Eigen::AngleAxisd error(r.enu_from_cam.transpose() * s.enu_from_cam);
  EXPECT_LT(error.angle() * 180.0 / M_PI, 0.2);
  EXPECT_GE(r.inliers.size(), 130u);
  EXPECT_LT(r.rms_reprojection_px, 1.0);
}

TEST(Pnp, BadGeometryIsAStatus) {
  PnpScene s = MakePnpScene(5, 0.0, 2);
  EXPECT_EQ(EstimateCameraPose(s.points, s.pixels, s.camera, PnpOptions()).status, PnpStatus::kTooFewPoints);
  // All points on one line.
  s = MakePnpScene(30, 0.0, 3);
  for (size_t i = 0; i < s.points.size(); ++i) {
    s.points[i] = s.center + Eigen::Vector3d(1.0, 10.0 + i, 0.0);
  }
  const PnpResult r = EstimateCameraPose(s.points, s.pixels, s.camera, PnpOptions());
  EXPECT_NE(r.status, PnpStatus::kOk);
  // Pure noise.
  s = MakePnpScene(60, 1.0, 4);
  EXPECT_NE(EstimateCameraPose(s.points, s.pixels, s.camera, PnpOptions()).status, PnpStatus::kOk);
}

TEST(Pnp, RejectsBadInput) {
  PnpScene s = MakePnpScene(20, 0.0, 5);
  s.pixels.pop_back();
  EXPECT_THROW(EstimateCameraPose(s.points, s.pixels, s.camera, PnpOptions()), std::invalid_argument);
  s = MakePnpScene(20, 0.0, 5);
  s.points[3].x() = std::numeric_limits<double>::infinity();
  EXPECT_THROW(EstimateCameraPose(s.points, s.pixels, s.camera, PnpOptions()), std::invalid_argument);
  PnpOptions bad;
  bad.confidence = 1.0;
  EXPECT_FALSE(bad.Check(nullptr));
}

}  // namespace
}  // namespace gsvloc
