#include "gsvloc/relative_pose.h"

#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "gsvloc/camera.h"

namespace gsvloc {
namespace {

double AngleDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b)) * 180.0 / M_PI;
}

double RotationErrorDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a * b.transpose()).angle() * 180.0 / M_PI;
}

// Tracks of 300 points 5-40 m ahead seen from camera a (the origin) and camera b
// (p_b = R p_a + t, a forward step of 1 m turning 2 deg), with 0.3 px noise; the
// first 20 % are outliers, moved 5-20 px in image b.
struct Scene {
  Camera camera = Camera::FromFov(60.0, 640, 480);
  Eigen::Matrix3d rotation = Eigen::AngleAxisd(2.0 * M_PI / 180.0, Eigen::Vector3d::UnitY()).toRotationMatrix();
  Eigen::Vector3d translation;
  std::vector<Eigen::Vector2d> xy_a, xy_b;
  int outliers = 0;

  Scene() {
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> lateral(-15.0, 15.0), depth(5.0, 40.0), unit(0.0, 1.0);
    std::normal_distribution<double> noise(0.0, 0.3);
    translation = -rotation * Eigen::Vector3d(0.1, 0.0, 1.0);  // camera b's centre at (0.1, 0, 1) in a's axes
    const auto project = [&](const Eigen::Vector3d& p) {
      return Eigen::Vector2d(camera.fx * p.x() / p.z() + camera.cx, camera.fy * p.y() / p.z() + camera.cy);
    };
    while (xy_a.size() < 300) {
      const Eigen::Vector3d p(lateral(rng), 0.3 * lateral(rng), depth(rng));
      const Eigen::Vector3d pb = rotation * p + translation;
      const Eigen::Vector2d a = project(p), b = project(pb);
      if (pb.z() <= 0 || a.x() < 0 || a.x() > 639 || a.y() < 0 || a.y() > 479 || b.x() < 0 || b.x() > 639 ||
          b.y() < 0 || b.y() > 479) {
        continue;
      }
      Eigen::Vector2d moved = b + Eigen::Vector2d(noise(rng), noise(rng));
      if (xy_a.size() < 60) {
        const double angle = 2.0 * M_PI * unit(rng);
        moved += (5.0 + 15.0 * unit(rng)) * Eigen::Vector2d(std::cos(angle), std::sin(angle));
        ++outliers;
      }
      xy_a.push_back(a + Eigen::Vector2d(noise(rng), noise(rng)));
      xy_b.push_back(moved);
    }
  }
};

TEST(RefineRelativeMotion, ReachesTheTruthFromAPerturbedStartAndKeepsTheInliers) {
  const Scene scene;
  const Eigen::Matrix3d start_r =
      Eigen::AngleAxisd(0.1 * M_PI / 180.0, Eigen::Vector3d(1, 1, 0).normalized()).toRotationMatrix() *
      scene.rotation;
  const Eigen::Vector3d start_t =
      Eigen::AngleAxisd(1.0 * M_PI / 180.0, Eigen::Vector3d::UnitY()) * scene.translation.normalized();
  const RefinedMotion refined =
      RefineRelativeMotion(start_r, start_t, scene.xy_a, scene.xy_b, scene.camera, 1.0, 10);
  EXPECT_LT(RotationErrorDeg(refined.rotation, scene.rotation), 0.05);
  EXPECT_LT(AngleDeg(refined.translation, scene.translation.normalized()), 0.5);
  EXPECT_NEAR(refined.translation.norm(), 1.0, 1e-12);
  ASSERT_EQ(refined.inliers.size(), scene.xy_a.size());
  const auto essential = [](const Eigen::Matrix3d& r, const Eigen::Vector3d& t) {
    Eigen::Matrix3d skew;
    skew << 0.0, -t.z(), t.y(), t.z(), 0.0, -t.x(), -t.y(), t.x(), 0.0;
    return Eigen::Matrix3d(skew * r);
  };
  const Eigen::Matrix3d e_true = essential(scene.rotation, scene.translation);
  int kept_inliers = 0;
  for (size_t i = 0; i < refined.inliers.size(); ++i) {
    if (static_cast<int>(i) >= scene.outliers) {
      kept_inliers += refined.inliers[i];
    } else if (refined.inliers[i]) {
      // An outlier kept was moved along its epipolar line: the true motion cannot tell it either.
      EXPECT_LE(SampsonDistanceSqPx(e_true, scene.camera, scene.xy_a[i], scene.xy_b[i]), 1.5 * 1.5) << i;
    }
  }
  EXPECT_GE(kept_inliers, 0.97 * (scene.xy_a.size() - scene.outliers));
  // Every inlier is within the threshold of the refined motion.
  const Eigen::Matrix3d e = essential(refined.rotation, refined.translation);
  for (size_t i = 0; i < refined.inliers.size(); ++i) {
    EXPECT_EQ(refined.inliers[i],
              SampsonDistanceSqPx(e, scene.camera, scene.xy_a[i], scene.xy_b[i]) <= 1.0) << i;
  }
}

TEST(RefineRelativeMotion, NoRoundsGivesTheStartAndBadInputThrows) {
  const Scene scene;
  const RefinedMotion start =
      RefineRelativeMotion(scene.rotation, 2.0 * scene.translation, scene.xy_a, scene.xy_b, scene.camera, 1.0, 0);
  EXPECT_TRUE(start.rotation.isApprox(scene.rotation, 0.0));
  EXPECT_TRUE(start.translation.isApprox(scene.translation.normalized(), 1e-15));
  std::vector<Eigen::Vector2d> shorter(scene.xy_b.begin(), scene.xy_b.end() - 1);
  EXPECT_THROW(RefineRelativeMotion(scene.rotation, scene.translation, scene.xy_a, shorter, scene.camera, 1.0, 10),
               std::invalid_argument);
  EXPECT_THROW(RefineRelativeMotion(scene.rotation, Eigen::Vector3d::Zero(), scene.xy_a, scene.xy_b, scene.camera,
                                    1.0, 10),
               std::invalid_argument);
  EXPECT_THROW(RefineRelativeMotion(scene.rotation, scene.translation, scene.xy_a, scene.xy_b, scene.camera, 0.0, 10),
               std::invalid_argument);
  Camera bad = scene.camera;
  bad.fx = 0.0;
  EXPECT_THROW(RefineRelativeMotion(scene.rotation, scene.translation, scene.xy_a, scene.xy_b, bad, 1.0, 10),
               std::invalid_argument);
}

}  // namespace
}  // namespace gsvloc
