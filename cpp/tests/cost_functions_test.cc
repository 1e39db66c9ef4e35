#include "gsvloc/cost_functions.h"

#include <cmath>
#include <random>

#include <ceres/ceres.h>
#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "gsvloc/camera.h"
#include "gsvloc/geometry.h"

namespace gsvloc {
namespace {

PanoPose RandomPose(std::mt19937* rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  PanoPose pose;
  pose.enu_from_pano = Eigen::Quaterniond(EnuFromPano(180.0 * u(*rng), 3.0 * u(*rng), 3.0 * u(*rng)));
  pose.center_enu = Eigen::Vector3d(20.0 * u(*rng), 20.0 * u(*rng), 2.5 + u(*rng));
  return pose;
}

// The fixed-panorama cost is the free one at a zero correction with unit
// sigma: the same residuals and the same Jacobian with respect to the point,
// to the last bit, so that triangulation and the bundle agree exactly.
TEST(CostFunctions, FixedPanoBearingCostIsTheFreeCostAtZeroCorrection) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 200; ++trial) {
    const PanoPose pose = RandomPose(&rng);
    const Eigen::Vector3d bearing = Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized();
    // Points near the bearing, off it, and behind the panorama.
    const double range = 5.0 + 30.0 * (u(rng) + 1.0);
    const Eigen::Vector3d point = pose.center_enu + pose.enu_from_pano * (range * bearing) +
                                  Eigen::Vector3d(u(rng), u(rng), u(rng)) * (trial % 4 == 0 ? 40.0 : 2.0);

    const ceres::AutoDiffCostFunction<FixedPanoBearingCost, 2, 3> fixed(new FixedPanoBearingCost(pose, bearing));
    const ceres::AutoDiffCostFunction<PanoBearingCost, 2, 6, 3> free(new PanoBearingCost(pose, bearing, 1.0));
    const double delta[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    const double* fixed_parameters[1] = {point.data()};
    const double* free_parameters[2] = {delta, point.data()};
    double fixed_residual[2], free_residual[2];
    double fixed_jacobian[2 * 3], free_jacobian_delta[2 * 6], free_jacobian_point[2 * 3];
    double* fixed_jacobians[1] = {fixed_jacobian};
    double* free_jacobians[2] = {free_jacobian_delta, free_jacobian_point};
    ASSERT_TRUE(fixed.Evaluate(fixed_parameters, fixed_residual, fixed_jacobians));
    ASSERT_TRUE(free.Evaluate(free_parameters, free_residual, free_jacobians));
    for (int i = 0; i < 2; ++i) EXPECT_EQ(fixed_residual[i], free_residual[i]) << trial;
    for (int i = 0; i < 6; ++i) EXPECT_EQ(fixed_jacobian[i], free_jacobian_point[i]) << trial;

    // A sigma scales the free cost's residual and nothing else.
    const PanoBearingCost whitened(pose, bearing, 0.004);
    double r[2];
    ASSERT_TRUE(whitened(delta, point.data(), r));
    for (int i = 0; i < 2; ++i) EXPECT_NEAR(r[i], fixed_residual[i] / 0.004, 1e-12 * (1.0 + std::abs(r[i])));
  }
}

// A point theta off the bearing, in the horizontal plane, is theta / sigma
// away; the correction that rotates the panorama (or moves it) onto the
// point makes the residual vanish.
TEST(CostFunctions, PanoBearingCostMatchesTheAngleByHand) {
  PanoPose pose;  // Identity: the panorama's frame is ENU.
  pose.center_enu = Eigen::Vector3d(3.0, -2.0, 2.5);
  const Eigen::Vector3d north = Eigen::Vector3d::UnitY();
  const double sigma = 0.01;
  const PanoBearingCost cost(pose, north, sigma);
  for (const double theta : {0.0, 0.001, 0.1, 0.7, 2.5}) {
    // Rotating north by +theta about up gives (-sin theta, cos theta, 0).
    const Eigen::Vector3d point = pose.center_enu + 12.0 * Eigen::Vector3d(-std::sin(theta), std::cos(theta), 0.0);
    const double zero[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    double r[2];
    ASSERT_TRUE(cost(zero, point.data(), r));
    EXPECT_NEAR(std::hypot(r[0], r[1]), theta / sigma, 1e-9 * (1.0 + theta / sigma)) << theta;
    // The error lies along the east axis: nothing vertical.
    const Eigen::Matrix<double, 3, 2> tangent = TangentBasis(north);
    const Eigen::Vector3d off = r[0] * tangent.col(0) + r[1] * tangent.col(1);
    EXPECT_NEAR(off.z(), 0.0, 1e-9) << theta;
    if (theta > 0.0) EXPECT_LT(off.x(), 0.0) << theta;  // West of north, as the point.

    const double rotated[6] = {0.0, 0.0, theta, 0.0, 0.0, 0.0};
    ASSERT_TRUE(cost(rotated, point.data(), r));
    EXPECT_NEAR(std::hypot(r[0], r[1]), 0.0, 1e-9) << theta;
  }
  const double moved[6] = {0.0, 0.0, 0.0, 1.0, -0.5, 0.25};
  const Eigen::Vector3d point = pose.center_enu + Eigen::Vector3d(1.0, -0.5, 0.25) + 7.0 * north;
  double r[2];
  ASSERT_TRUE(cost(moved, point.data(), r));
  EXPECT_NEAR(std::hypot(r[0], r[1]), 0.0, 1e-12);
}

// The phone residual is the pinhole projection minus the pixel, over sigma.
TEST(CostFunctions, PhonePixelCostMatchesAHandProjection) {
  Camera camera;
  camera.fx = 500.0;
  camera.fy = 400.0;
  camera.cx = 320.0;
  camera.cy = 240.0;
  camera.width = 640;
  camera.height = 480;
  const PhonePixelCost cost(camera, Eigen::Vector2d(360.0, 300.0), 2.0);
  // cam_from_enu = identity (Eigen's x, y, z, w): the point (2, 4, 13) seen
  // from (1, 2, 3) is (1, 2, 10) in the camera, pixel
  // (500 * 0.1 + 320, 400 * 0.2 + 240) = (370, 320).
  const double identity[4] = {0.0, 0.0, 0.0, 1.0};
  const double center[3] = {1.0, 2.0, 3.0};
  const double point[3] = {2.0, 4.0, 13.0};
  double r[2];
  ASSERT_TRUE(cost(identity, center, point, r));
  EXPECT_NEAR(r[0], (370.0 - 360.0) / 2.0, 1e-12);
  EXPECT_NEAR(r[1], (320.0 - 300.0) / 2.0, 1e-12);
  // A quarter turn about the camera's z axis: camera (x, y) = (-y, x) of the
  // offset, so (1, 2, 10) appears at (-2, 1, 10): pixel (220, 280).
  const double s = std::sqrt(0.5);
  const double quarter[4] = {0.0, 0.0, s, s};
  ASSERT_TRUE(cost(quarter, center, point, r));
  EXPECT_NEAR(r[0], (500.0 * -0.2 + 320.0 - 360.0) / 2.0, 1e-9);
  EXPECT_NEAR(r[1], (400.0 * 0.1 + 240.0 - 300.0) / 2.0, 1e-9);
  // Behind the camera: no residual.
  const double behind[3] = {2.0, 4.0, -13.0};
  EXPECT_FALSE(cost(identity, center, behind, r));
}

// The priors are the coordinate differences over their sigmas.
TEST(CostFunctions, PriorsAreWhitenedDifferences) {
  Eigen::Matrix<double, 6, 1> weights;
  weights << 1.0, 2.0, 0.0, 4.0, 5.0, 6.0;
  const PanoPriorCost pano(weights);
  const double delta[6] = {0.5, -0.5, 3.0, 1.0, 0.0, -2.0};
  double r6[6];
  ASSERT_TRUE(pano(delta, r6));
  const double expected6[6] = {0.5, -1.0, 0.0, 4.0, 0.0, -12.0};
  for (int i = 0; i < 6; ++i) EXPECT_EQ(r6[i], expected6[i]) << i;

  const PhonePriorCost phone(Eigen::Vector3d(10.0, 20.0, 30.0), 4.0);
  const double center[3] = {14.0, 18.0, -100.0};
  double r2[2];
  ASSERT_TRUE(phone(center, r2));
  EXPECT_EQ(r2[0], 1.0);
  EXPECT_EQ(r2[1], -0.5);

  const WeakPointPriorCost weak(Eigen::Vector3d(1.0, 2.0, 3.0), 1000.0);
  const double p[3] = {1001.0, 2.0, -997.0};
  double r3[3];
  ASSERT_TRUE(weak(p, r3));
  EXPECT_NEAR(r3[0], 1.0, 1e-15);
  EXPECT_EQ(r3[1], 0.0);
  EXPECT_NEAR(r3[2], -1.0, 1e-15);
}

}  // namespace
}  // namespace gsvloc
