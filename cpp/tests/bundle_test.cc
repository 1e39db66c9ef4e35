#include "gsvloc/bundle.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "gsvloc/backproject.h"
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
  // (points, outlier share): both solvers on 30 %, the 3-point one on 60 % too.
  for (const auto solver : {PnpMinimalSolver::kP3p, PnpMinimalSolver::kEpnp}) {
    for (const auto& [n, outliers] : {std::pair<int, double>{200, 0.3}, std::pair<int, double>{1000, 0.6}}) {
      if (solver == PnpMinimalSolver::kEpnp && outliers > 0.5) continue;
      const PnpScene s = MakePnpScene(n, outliers, 1);
      PnpOptions options;
      options.minimal_solver = solver;
      const PnpResult r = EstimateCameraPose(s.points, s.pixels, s.camera, options);
      const std::string what = std::string(ToString(solver)) + ", " + std::to_string(n) + " points";
      ASSERT_EQ(r.status, PnpStatus::kOk) << what << ": " << ToString(r.status);
      EXPECT_LT((r.center_enu - s.center).norm(), 0.1) << what;
      const Eigen::AngleAxisd error(r.enu_from_cam.transpose() * s.enu_from_cam);
      EXPECT_LT(error.angle() * 180.0 / M_PI, 0.2) << what;
      // Of the true inliers (0.5 px noise, a 4 px threshold) nearly all are found, and no outlier is among them
      // unless it falls on its point's pixel by chance.
      int true_found = 0, false_found = 0;
      for (const int i : r.inliers) (i < outliers * n ? false_found : true_found) += 1;
      EXPECT_GE(true_found, 0.97 * (1.0 - outliers) * n) << what;
      EXPECT_LE(false_found, 0.01 * n) << what;
      EXPECT_LT(r.rms_reprojection_px, 1.0) << what;
    }
  }
}

// Exact correspondences: a pose from three of them reprojects all the others
// to 1e-4 px, for many poses (the minimal solver itself, before any refit).
TEST(Pnp, ThreePointSolverIsExact) {
  for (unsigned seed = 0; seed < 20; ++seed) {
    PnpScene s = MakePnpScene(40, 0.0, 100 + seed);
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    s.enu_from_cam = EnuFromVirtualCam(180.0 * u(rng), 10.0 * u(rng), 5.0 * u(rng));
    for (size_t i = 0; i < s.points.size(); ++i) {
      const Eigen::Vector3d pc = s.enu_from_cam.transpose() * (s.points[i] - s.center);
      if (pc.z() <= 0.1) s.points[i] = s.center + s.enu_from_cam * Eigen::Vector3d(pc.x(), pc.y(), 5.0 + u(rng));
      const Eigen::Vector3d q = s.enu_from_cam.transpose() * (s.points[i] - s.center);
      s.pixels[i] = Eigen::Vector2d(s.camera.fx * q.x() / q.z() + s.camera.cx, s.camera.fy * q.y() / q.z() + s.camera.cy);
    }
    PnpOptions options;
    options.ransac_threshold_px = 1e-4;
    options.min_inliers = 40;
    options.local_iterations = 0;
    options.max_iterations = 50;
    const PnpResult r = EstimateCameraPose(s.points, s.pixels, s.camera, options);
    ASSERT_EQ(r.status, PnpStatus::kOk) << "seed " << seed << ": " << ToString(r.status) << ", " << r.inliers.size();
    EXPECT_LT((r.center_enu - s.center).norm(), 1e-6) << seed;
  }
}

TEST(Pnp, ThreePointRansacIsDeterministicForASeed) {
  const PnpScene s = MakePnpScene(300, 0.5, 9);
  PnpOptions options;
  const PnpResult a = EstimateCameraPose(s.points, s.pixels, s.camera, options);
  const PnpResult b = EstimateCameraPose(s.points, s.pixels, s.camera, options);
  ASSERT_EQ(a.status, PnpStatus::kOk);
  EXPECT_EQ(a.inliers, b.inliers);
  EXPECT_EQ(a.center_enu, b.center_enu);
  EXPECT_EQ(a.enu_from_cam, b.enu_from_cam);
  options.seed = 1;
  const PnpResult c = EstimateCameraPose(s.points, s.pixels, s.camera, options);
  ASSERT_EQ(c.status, PnpStatus::kOk);
  EXPECT_LT((c.center_enu - a.center_enu).norm(), 0.05);  // another seed: the same pose to the noise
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
  bad = PnpOptions();
  bad.local_iterations = -1;
  EXPECT_FALSE(bad.Check(nullptr));
  EXPECT_EQ(PnpMinimalSolverFromString("epnp"), PnpMinimalSolver::kEpnp);
  EXPECT_THROW(PnpMinimalSolverFromString("p4p"), std::invalid_argument);
}


// ---------------------------------------------------------------------------
// Local bundle adjustment.
// ---------------------------------------------------------------------------

constexpr double kDegPerRad = 180.0 / M_PI;

// Synthetic street for the local bundle: facades at x = -9 and x = 9 m, a
// back wall at y = 60 m and the ground at z = 0; four panoramas 10 m apart
// along the street (slightly tilted, different headings) and a phone between
// the second and the third, looking up the street.
struct BundleScene {
  BundleInput input;
  Eigen::Matrix3d enu_from_cam = Eigen::Matrix3d::Identity();
  Eigen::Vector3d center_enu{1.5, 4.0, 1.4};
  std::vector<Eigen::Vector3d> points_enu;  // True point of each track.
  std::vector<bool> outlier;                // The track's pixel is a gross outlier.
};

// `num_tracks` tracks, each seen by two to four panoramas; pixels carry
// 0.5 px and bearings 0.5 / f rad of noise, and the first
// outlier_fraction * num_tracks pixels are replaced by random pixels at
// least 30 px from the truth.
BundleScene MakeBundleScene(int num_tracks, double outlier_fraction, unsigned seed) {
  BundleScene s;
  s.input.camera = Camera::FromFov(60.0, 640, 480);
  const Camera& cam = s.input.camera;
  for (int i = 0; i < 4; ++i) {
    PanoPose pose;
    pose.enu_from_pano = Eigen::Quaterniond(EnuFromPano(20.0 * i - 15.0, 0.8 * i - 1.0, 0.5 - 0.3 * i));
    pose.center_enu = Eigen::Vector3d(0.3 * i - 0.5, 10.0 * i - 10.0, 2.5 + 0.1 * i);
    s.input.panoramas.push_back(pose);
  }
  s.enu_from_cam = EnuFromVirtualCam(8.0, 3.0, -1.0);
  s.input.prior_center_enu = s.center_enu + Eigen::Vector3d(0.5, -0.7, 0.0);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  std::normal_distribution<double> pixel_noise(0.0, 0.5);
  std::normal_distribution<double> bearing_noise(0.0, 0.5 / cam.fx);
  for (int i = 0; i < num_tracks; ++i) {
    const Eigen::Vector2d px(cam.width * u01(rng) - 0.5, cam.height * u01(rng) - 0.5);
    const Eigen::Vector3d ray = s.enu_from_cam * Eigen::Vector3d((px.x() - cam.cx) / cam.fx,
                                                                 (px.y() - cam.cy) / cam.fy, 1.0);
    double depth = (60.0 - s.center_enu.y()) / ray.y();
    depth = std::min(depth, ((ray.x() > 0 ? 9.0 : -9.0) - s.center_enu.x()) / ray.x());
    if (ray.z() < 0.0) depth = std::min(depth, -s.center_enu.z() / ray.z());
    const Eigen::Vector3d point = s.center_enu + depth * ray;

    BundleTrack track;
    track.pixel = px + Eigen::Vector2d(pixel_noise(rng), pixel_noise(rng));
    const bool outlier = i < outlier_fraction * num_tracks;
    if (outlier) {
      do {
        track.pixel = Eigen::Vector2d(cam.width * u01(rng) - 0.5, cam.height * u01(rng) - 0.5);
      } while ((track.pixel - px).norm() < 30.0);
    }
    const int first = static_cast<int>(4 * u01(rng)) % 4;
    for (int k = 0; k < 4; ++k) {
      const int p = (first + k) % 4;
      if (k >= 2 && u01(rng) < 0.4) continue;
      const PanoPose& pose = s.input.panoramas[p];
      const Eigen::Vector3d b = Bearing(pose, point);
      const Eigen::Matrix<double, 3, 2> tangent = TangentBasis(b);
      track.panoramas.push_back(p);
      track.bearings.push_back(
          (b + tangent * Eigen::Vector2d(bearing_noise(rng), bearing_noise(rng))).normalized());
    }
    s.input.tracks.push_back(track);
    s.points_enu.push_back(point);
    s.outlier.push_back(outlier);
  }
  return s;
}

double RotationErrorDeg(const Eigen::Matrix3d& enu_from_cam, const Eigen::Matrix3d& truth) {
  return Eigen::AngleAxisd(enu_from_cam.transpose() * truth).angle() * kDegPerRad;
}

// InitializeLocalBundle and, when it succeeds, SolveLocalBundle from its
// output; a failed initialisation comes back as the result's status.
BundleResult InitializeAndSolve(const BundleInput& input, const BundleOptions& options) {
  const BundleInit init = InitializeLocalBundle(input, options);
  if (init.status != BundleStatus::kOk) {
    BundleResult failed;
    failed.status = init.status;
    return failed;
  }
  return SolveLocalBundle(input, init.enu_from_cam, init.center_enu, init.points_enu, init.valid, options,
                          init.observation_used);
}

// Options with the panoramas free about their metadata under a Gaussian prior.
BundleOptions FreePanoramasWithPrior() {
  BundleOptions options;
  options.pano_position_sigma_m = 0.5;
  options.pano_heading_sigma_deg = 1.0;
  return options;
}

TEST(BundleOptions, DefaultsAreValidAndEachBadValueIsNamed) {
  std::string error;
  EXPECT_TRUE(BundleOptions().Check(&error)) << error;
  EXPECT_TRUE(BundleOptions().Check(nullptr));
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  const std::vector<std::pair<std::string, BundleOptions>> cases = [&] {
    std::vector<std::pair<std::string, BundleOptions>> out;
    const auto add = [&out](const std::string& field, auto set) {
      BundleOptions o;
      set(&o);
      out.emplace_back(field, o);
    };
    add("position_bound_m", [](BundleOptions* o) { o->position_bound_m = -1.0; });
    add("position_bound_m", [nan](BundleOptions* o) { o->position_bound_m = nan; });
    add("rotation_bound_deg", [](BundleOptions* o) { o->rotation_bound_deg = 91.0; });
    add("rotation_bound_deg", [](BundleOptions* o) { o->rotation_bound_deg = -0.1; });
    add("pano_position_sigma_m", [](BundleOptions* o) { o->pano_position_sigma_m = -0.5; });
    add("pano_heading_sigma_deg", [inf](BundleOptions* o) { o->pano_heading_sigma_deg = inf; });
    add("pano_tilt_sigma_deg", [](BundleOptions* o) { o->pano_tilt_sigma_deg = 0.0; });
    add("pano_position_cauchy_sigmas", [](BundleOptions* o) { o->pano_position_cauchy_sigmas = -1.0; });
    add("pano_position_cauchy_sigmas", [nan](BundleOptions* o) { o->pano_position_cauchy_sigmas = nan; });
    add("pixel_sigma_px", [](BundleOptions* o) { o->pixel_sigma_px = 0.0; });
    add("bearing_sigma_rad", [nan](BundleOptions* o) { o->bearing_sigma_rad = nan; });
    add("tukey_c", [](BundleOptions* o) { o->tukey_c = -3.0; });
    add("initial_scale", [](BundleOptions* o) { o->initial_scale = 0.5; });
    add("num_stages", [](BundleOptions* o) { o->num_stages = 0; });
    add("max_iterations", [](BundleOptions* o) { o->max_iterations = 0; });
    add("num_threads", [](BundleOptions* o) { o->num_threads = -1; });
    add("min_inliers", [](BundleOptions* o) { o->min_inliers = 2; });
    add("min_depth_m", [](BundleOptions* o) { o->min_depth_m = -0.1; });
    add("essential_threshold_px", [](BundleOptions* o) { o->essential_threshold_px = 0.0; });
    add("essential_iterations", [](BundleOptions* o) { o->essential_iterations = 0; });
    add("min_pair_matches", [](BundleOptions* o) { o->min_pair_matches = 7; });
    add("max_start_prior_sigmas", [](BundleOptions* o) { o->max_start_prior_sigmas = -1.0; });
    add("variance_prior_dof", [nan](BundleOptions* o) { o->variance_prior_dof = nan; });
    add("variance_prior_dof", [](BundleOptions* o) { o->variance_prior_dof = -1.0; });
    return out;
  }();
  const BundleScene scene = MakeBundleScene(20, 0.0, 1);
  for (const auto& [field, options] : cases) {
    error.clear();
    EXPECT_FALSE(options.Check(&error)) << field;
    EXPECT_FALSE(options.Check(nullptr)) << field;
    EXPECT_NE(error.find(field), std::string::npos) << field << ": " << error;
    // Both entry points refuse the options rather than run with them.
    EXPECT_THROW(InitializeLocalBundle(scene.input, options), std::invalid_argument) << field;
    EXPECT_THROW(SolveLocalBundle(scene.input, scene.enu_from_cam, scene.center_enu, scene.points_enu,
                                  std::vector<bool>(scene.points_enu.size(), true), options),
                 std::invalid_argument)
        << field;
  }
}

TEST(BundleInput, CheckRejectsMalformedTracks) {
  const BundleScene scene = MakeBundleScene(20, 0.0, 2);
  EXPECT_NO_THROW(scene.input.Check("test"));
  const std::vector<bool> valid(scene.points_enu.size(), true);
  const auto expect_rejected = [&](const BundleInput& input, const std::string& what) {
    try {
      input.Check("test_fn");
      ADD_FAILURE() << what << ": no exception";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("test_fn"), std::string::npos) << what << ": " << e.what();
    }
    EXPECT_THROW(InitializeLocalBundle(input, BundleOptions()), std::invalid_argument) << what;
    EXPECT_THROW(SolveLocalBundle(input, scene.enu_from_cam, scene.center_enu, scene.points_enu, valid,
                                  BundleOptions()),
                 std::invalid_argument)
        << what;
  };
  BundleInput input = scene.input;
  input.tracks[3].bearings[0] *= 1.01;
  expect_rejected(input, "bearing not unit");
  input = scene.input;
  input.tracks[3].bearings[1].x() = std::numeric_limits<double>::quiet_NaN();
  expect_rejected(input, "bearing not finite");
  input = scene.input;
  input.tracks[5].bearings.pop_back();
  expect_rejected(input, "one bearing short");
  input = scene.input;
  input.tracks[7].panoramas[0] = 4;
  expect_rejected(input, "panorama index past the end");
  input = scene.input;
  input.tracks[7].panoramas[0] = -1;
  expect_rejected(input, "negative panorama index");
  input = scene.input;
  input.tracks[9].panoramas[1] = input.tracks[9].panoramas[0];
  expect_rejected(input, "panorama named twice");
  input = scene.input;
  input.tracks[11].pixel.y() = std::numeric_limits<double>::infinity();
  expect_rejected(input, "pixel not finite");
  input = scene.input;
  input.panoramas[2].enu_from_pano.coeffs() *= 2.0;
  expect_rejected(input, "panorama quaternion not unit");
  input = scene.input;
  input.prior_position_sigma_m = -1.0;
  expect_rejected(input, "negative prior sigma");

  // SolveLocalBundle's own arguments.
  const BundleOptions options;
  EXPECT_THROW(SolveLocalBundle(scene.input, scene.enu_from_cam, scene.center_enu,
                                std::vector<Eigen::Vector3d>(3), valid, options),
               std::invalid_argument);
  EXPECT_THROW(SolveLocalBundle(scene.input, scene.enu_from_cam, scene.center_enu, scene.points_enu,
                                std::vector<bool>(2, true), options),
               std::invalid_argument);
  EXPECT_THROW(SolveLocalBundle(scene.input, 2.0 * scene.enu_from_cam, scene.center_enu, scene.points_enu,
                                valid, options),
               std::invalid_argument);
  EXPECT_THROW(SolveLocalBundle(scene.input, -scene.enu_from_cam, scene.center_enu, scene.points_enu, valid,
                                options),
               std::invalid_argument);
  EXPECT_THROW(SolveLocalBundle(scene.input, scene.enu_from_cam,
                                Eigen::Vector3d(0, std::numeric_limits<double>::quiet_NaN(), 0),
                                scene.points_enu, valid, options),
               std::invalid_argument);
  std::vector<std::vector<bool>> observation_used(scene.input.tracks.size());
  for (size_t t = 0; t < observation_used.size(); ++t) {
    observation_used[t].assign(scene.input.tracks[t].panoramas.size(), true);
  }
  EXPECT_NO_THROW(SolveLocalBundle(scene.input, scene.enu_from_cam, scene.center_enu, scene.points_enu, valid,
                                   options, observation_used));
  observation_used[4].pop_back();
  EXPECT_THROW(SolveLocalBundle(scene.input, scene.enu_from_cam, scene.center_enu, scene.points_enu, valid, options,
                                observation_used),
               std::invalid_argument);
  observation_used.pop_back();
  EXPECT_THROW(SolveLocalBundle(scene.input, scene.enu_from_cam, scene.center_enu, scene.points_enu, valid, options,
                                observation_used),
               std::invalid_argument);
}

// Recovery with exact metadata and 20% gross outliers, checked for both ways
// of treating the panoramas.
void ExpectRecovered(const BundleScene& scene, const BundleOptions& options) {
  const BundleInit init = InitializeLocalBundle(scene.input, options);
  ASSERT_EQ(init.status, BundleStatus::kOk) << ToString(init.status);
  const BundleResult r = SolveLocalBundle(scene.input, init.enu_from_cam, init.center_enu, init.points_enu,
                                          init.valid, options, init.observation_used);
  ASSERT_EQ(r.status, BundleStatus::kOk) << ToString(r.status);
  EXPECT_LT((r.center_enu - scene.center_enu).norm(), 0.2) << r.center_enu.transpose();
  EXPECT_LT(RotationErrorDeg(r.enu_from_cam, scene.enu_from_cam), 0.5);

  int outliers = 0, outliers_flagged = 0, good = 0, good_inliers = 0;
  for (size_t t = 0; t < scene.outlier.size(); ++t) {
    if (scene.outlier[t]) {
      ++outliers;
      outliers_flagged += !r.inlier[t];
    } else {
      ++good;
      good_inliers += r.inlier[t];
    }
  }
  EXPECT_GE(outliers_flagged, 0.9 * outliers) << outliers_flagged << " of " << outliers;
  EXPECT_GE(good_inliers, 0.9 * good) << good_inliers << " of " << good;
  EXPECT_EQ(r.num_inliers, good_inliers + outliers - outliers_flagged);
  // Pixel noise is 0.5 px per axis: about 0.7 px RMS.
  EXPECT_GT(r.rms_reprojection_px, 0.3);
  EXPECT_LT(r.rms_reprojection_px, 1.5);
  // Inlier points land on the true facade points (far points along the
  // street have little parallax, so the median, not the worst).
  std::vector<double> point_errors_m;
  for (size_t t = 0; t < scene.points_enu.size(); ++t) {
    if (r.inlier[t] && !scene.outlier[t]) point_errors_m.push_back((r.points_enu[t] - scene.points_enu[t]).norm());
  }
  ASSERT_FALSE(point_errors_m.empty());
  std::nth_element(point_errors_m.begin(), point_errors_m.begin() + point_errors_m.size() / 2, point_errors_m.end());
  EXPECT_LT(point_errors_m[point_errors_m.size() / 2], 0.1);

  ASSERT_TRUE(r.covariance_ok);
  const Eigen::Matrix3d& cov = r.center_covariance;
  ASSERT_TRUE(cov.allFinite());
  EXPECT_LT((cov - cov.transpose()).norm(), 1e-9 * cov.norm());
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  EXPECT_GT(eig.eigenvalues().minCoeff(), 0.0) << eig.eigenvalues().transpose();
  // A few centimetres, not metres, for 60 inliers at 10 to 60 m.
  EXPECT_LT(std::sqrt(eig.eigenvalues().maxCoeff()), 0.5) << eig.eigenvalues().transpose();
}

TEST(LocalBundle, RecoversThePhoneWithFixedPanoramas) {
  BundleOptions options;
  options.fix_panoramas = true;
  const BundleScene scene = MakeBundleScene(80, 0.2, 11);
  ExpectRecovered(scene, options);
  const BundleResult r = InitializeAndSolve(scene.input, options);
  for (size_t p = 0; p < r.pano_deltas.size(); ++p) {
    EXPECT_EQ(r.pano_deltas[p], (Eigen::Matrix<double, 6, 1>::Zero())) << p;
    EXPECT_EQ(r.panoramas[p].center_enu, scene.input.panoramas[p].center_enu) << p;
  }
}

TEST(LocalBundle, RecoversThePhoneWithFreePanoramasAndAPrior) {
  const BundleScene scene = MakeBundleScene(80, 0.2, 12);
  ExpectRecovered(scene, FreePanoramasWithPrior());
  // The adjusted panoramas stay near their (exact) metadata.
  const BundleResult r = InitializeAndSolve(scene.input, FreePanoramasWithPrior());
  ASSERT_EQ(r.status, BundleStatus::kOk) << ToString(r.status);
  for (size_t p = 0; p < r.panoramas.size(); ++p) {
    EXPECT_LT((r.panoramas[p].center_enu - scene.input.panoramas[p].center_enu).norm(), 0.3) << p;
    EXPECT_LT(r.panoramas[p].enu_from_pano.angularDistance(scene.input.panoramas[p].enu_from_pano) * kDegPerRad,
              0.5)
        << p;
    EXPECT_GT(r.pano_inliers[p], 10) << p;
  }
}

// The scenes' noise is 0.5 px (and 0.5 / f rad) while the default sigmas
// say 2 px: the variance factor finds (0.5 / 2)^2, and the covariance
// scaled by it holds the errors as a chi-square of 3 dof does, where the
// unscaled one is 16 times too wide.
TEST(LocalBundle, VarianceFactorIsTheFitsNoiseAndScalesTheCovariance) {
  BundleOptions options;
  options.fix_panoramas = true;
  BundleOptions scaled = options;
  scaled.scale_covariance = true;
  BundleOptions matched = options;
  matched.pixel_sigma_px = 0.5;
  matched.bearing_sigma_rad = 0.5 / 554.26;
  double nees = 0.0, nees_unscaled = 0.0;
  constexpr int kRuns = 24;
  for (int run = 0; run < kRuns; ++run) {
    const BundleScene scene = MakeBundleScene(120, 0.1, 300 + run);
    const BundleResult plain = InitializeAndSolve(scene.input, options);
    const BundleResult r = InitializeAndSolve(scene.input, scaled);
    ASSERT_EQ(r.status, BundleStatus::kOk) << run;
    ASSERT_TRUE(r.covariance_ok && plain.covariance_ok) << run;
    EXPECT_GT(r.redundancy, 300) << run;
    EXPECT_NEAR(r.variance_factor, 0.0625, 0.02) << run;
    EXPECT_EQ(plain.covariance_scale, 1.0) << run;
    EXPECT_EQ(plain.variance_factor, r.variance_factor) << run;
    EXPECT_EQ(r.center_enu, plain.center_enu) << run;  // The solve is the same; only its covariance changes.
    const double dof = scaled.variance_prior_dof;
    EXPECT_DOUBLE_EQ(r.covariance_scale, (dof + r.redundancy * r.variance_factor) / (dof + r.redundancy)) << run;
    // The panoramas held, every observation is an image one: the whole covariance scales.
    EXPECT_TRUE(r.center_covariance.isApprox(r.covariance_scale * plain.center_covariance, 1e-6)) << run;
    const BundleResult m = InitializeAndSolve(scene.input, matched);
    ASSERT_EQ(m.status, BundleStatus::kOk) << run;
    EXPECT_NEAR(m.variance_factor, 1.0, 0.25) << run;
    const Eigen::Vector3d e = r.center_enu - scene.center_enu;
    nees += e.dot(r.center_covariance.inverse() * e) / kRuns;
    nees_unscaled += e.dot(plain.center_covariance.inverse() * e) / kRuns;
  }
  // chi-square(3): mean 3; the mean of 24 lies in [1.9, 4.3] with 99.9 %.
  EXPECT_GT(nees, 1.9);
  EXPECT_LT(nees, 4.3);
  EXPECT_LT(nees_unscaled, 0.5);
}

// With a panorama prior only the image observations are rescaled: the
// covariance lies between the unscaled one and the unscaled one times the
// scale.
TEST(LocalBundle, ScaledCovarianceKeepsThePriorsWeight) {
  const BundleScene scene = MakeBundleScene(120, 0.1, 41);
  BundleOptions options = FreePanoramasWithPrior();
  const BundleResult plain = InitializeAndSolve(scene.input, options);
  options.scale_covariance = true;
  const BundleResult r = InitializeAndSolve(scene.input, options);
  ASSERT_EQ(r.status, BundleStatus::kOk);
  ASSERT_TRUE(r.covariance_ok && plain.covariance_ok);
  ASSERT_LT(r.covariance_scale, 0.2);
  const Eigen::Vector3d above = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(
                                    plain.center_covariance - r.center_covariance).eigenvalues();
  const Eigen::Vector3d below = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(
                                    r.center_covariance - r.covariance_scale * plain.center_covariance).eigenvalues();
  EXPECT_GT(above.minCoeff(), 0.0);
  EXPECT_GT(below.minCoeff(), 0.0);
}

TEST(LocalBundle, PanoramaBoundsHoldAgainstLargeMetadataErrors) {
  const BundleScene truth = MakeBundleScene(80, 0.0, 13);
  // Metadata 3 m and 4 deg off per panorama, the bounds 1 m and 1 deg.
  BundleInput input = truth.input;
  for (size_t p = 0; p < input.panoramas.size(); ++p) {
    const double sign = p % 2 == 0 ? 1.0 : -1.0;
    input.panoramas[p].center_enu += sign * Eigen::Vector3d(3.0, -2.0, 1.5);
    input.panoramas[p].enu_from_pano =
        Eigen::Quaterniond(Eigen::AngleAxisd(sign * 4.0 / kDegPerRad, Eigen::Vector3d::UnitZ())) *
        input.panoramas[p].enu_from_pano;
  }
  const std::vector<bool> valid(truth.points_enu.size(), true);
  for (const bool with_prior : {false, true}) {
    BundleOptions options = with_prior ? FreePanoramasWithPrior() : BundleOptions();
    options.position_bound_m = 1.0;
    options.rotation_bound_deg = 1.0;
    options.compute_covariance = false;
    // A constant that cuts nothing here, so that every panorama is pulled.
    options.tukey_c = 1e3;
    options.num_stages = 1;
    // From the true phone pose and points, which pull every panorama towards
    // its true pose, beyond the bounds.
    const BundleResult r =
        SolveLocalBundle(input, truth.enu_from_cam, truth.center_enu, truth.points_enu, valid, options);
    ASSERT_TRUE(r.status == BundleStatus::kOk || r.status == BundleStatus::kTooFewInliers) << ToString(r.status);
    ASSERT_EQ(r.pano_deltas.size(), input.panoramas.size());
    double largest_m = 0.0;
    for (size_t p = 0; p < input.panoramas.size(); ++p) {
      const Eigen::Matrix<double, 6, 1>& d = r.pano_deltas[p];
      for (int i = 0; i < 3; ++i) {
        EXPECT_LE(std::abs(d[i]), options.rotation_bound_deg / kDegPerRad + 1e-9) << p << " " << i;
        EXPECT_LE(std::abs(d[3 + i]), options.position_bound_m + 1e-9) << p << " " << i;
        largest_m = std::max(largest_m, std::abs(d[3 + i]));
      }
      // The adjusted pose is the metadata moved by the delta.
      EXPECT_LT((r.panoramas[p].center_enu - input.panoramas[p].center_enu - d.tail<3>()).norm(), 1e-9) << p;
      const Eigen::Vector3d rot = d.head<3>();
      const Eigen::Quaterniond expected =
          rot.norm() > 0.0 ? Eigen::Quaterniond(Eigen::AngleAxisd(rot.norm(), rot.normalized())) *
                                 input.panoramas[p].enu_from_pano
                           : input.panoramas[p].enu_from_pano;
      EXPECT_LT(r.panoramas[p].enu_from_pano.angularDistance(expected), 1e-9) << p;
    }
    // The errors really press against the bounds.
    EXPECT_GT(largest_m, 0.5 * options.position_bound_m) << with_prior;
  }
}

// One panorama's metadata 3 m off: under the Gaussian prior it drags the
// phone; under the Cauchy prior it follows its rays back to its true place
// and the phone stays where the other three put it.
TEST(LocalBundle, CauchyPanoramaPriorLetsAnOutlierPanoramaGo) {
  const BundleScene truth = MakeBundleScene(120, 0.0, 31);
  BundleInput input = truth.input;
  const Eigen::Vector3d offset(1.2, -0.9, 0.0);
  input.panoramas[2].center_enu += offset;
  double gaussian_error_m = 0.0;
  for (const double cauchy : {0.0, 1.0}) {
    BundleOptions options = FreePanoramasWithPrior();
    options.pano_position_cauchy_sigmas = cauchy;
    const BundleResult r = InitializeAndSolve(input, options);
    ASSERT_EQ(r.status, BundleStatus::kOk) << "cauchy " << cauchy << ": " << ToString(r.status);
    const double error_m = (r.center_enu - truth.center_enu).norm();
    const double pano_error_m = (r.panoramas[2].center_enu - truth.input.panoramas[2].center_enu).norm();
    if (cauchy == 0.0) {
      gaussian_error_m = error_m;
      EXPECT_GT(error_m, 0.3);  // the Gaussian prior's pull, about the offset over the panoramas
    } else {
      EXPECT_LT(error_m, 0.3 * gaussian_error_m);
      EXPECT_LT(pano_error_m, 0.5) << "the outlier panorama's centre, moved by " << r.pano_deltas[2].tail<3>().transpose();
      EXPECT_TRUE(r.covariance_ok);
    }
  }
}

// The sensitivity of the phone centre to each panorama's metadata centre is
// the derivative of the solution: moving one panorama's metadata (by 0.5 m,
// 0.1 m under the Cauchy prior) and solving again from the same start moves
// the phone by J times that. Under
// the Cauchy prior J is the Gauss-Newton one (rho' only, as the covariance),
// the exact derivative where the metadata errors are well within the loss'
// scale. Moving every panorama moves the phone with them: the J sum to about
// the identity.
TEST(LocalBundle, PanoCenterSensitivityIsTheSolutionsDerivative) {
  const BundleScene truth = MakeBundleScene(120, 0.0, 31);
  const std::vector<Eigen::Vector3d> errors = {{0.4, -0.3, 0.0}, {-0.6, 0.2, 0.1}, {0.1, 0.7, 0.0}, {-0.2, -0.5, -0.1}};
  ASSERT_EQ(truth.input.panoramas.size(), errors.size());
  for (const double cauchy : {0.0, 1.0}) {
    // Metadata errors of the order of the prior (Gaussian), or well inside the Cauchy loss' scale.
    const double scale = cauchy > 0.0 ? 0.2 : 1.0;
    BundleInput input = truth.input;
    for (size_t p = 0; p < errors.size(); ++p) input.panoramas[p].center_enu += scale * errors[p];
    BundleOptions options = FreePanoramasWithPrior();
    options.pano_position_cauchy_sigmas = cauchy;
    options.max_iterations = 200;
    const BundleInit init = InitializeLocalBundle(input, options);
    ASSERT_EQ(init.status, BundleStatus::kOk);
    const auto solve = [&](const BundleInput& in) {
      return SolveLocalBundle(in, init.enu_from_cam, init.center_enu, init.points_enu, init.valid, options,
                              init.observation_used);
    };
    const BundleResult base = solve(input);
    ASSERT_EQ(base.status, BundleStatus::kOk) << ToString(base.status);
    ASSERT_TRUE(base.covariance_ok);
    ASSERT_EQ(base.pano_center_sensitivity.size(), input.panoramas.size());
    Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
    for (size_t p = 0; p < input.panoramas.size(); ++p) {
      const Eigen::Matrix3d& j = base.pano_center_sensitivity[p];
      sum += j;
      for (int axis = 0; axis < 2; ++axis) {
        BundleInput moved = input;
        const Eigen::Vector3d step = (cauchy > 0.0 ? 0.1 : 0.5) * Eigen::Vector3d::Unit(axis);
        moved.panoramas[p].center_enu += step;
        const BundleResult r = solve(moved);
        ASSERT_EQ(r.status, BundleStatus::kOk);
        const Eigen::Vector3d actual = r.center_enu - base.center_enu;
        const Eigen::Vector3d predicted = j * step;
        EXPECT_LT((actual - predicted).norm(), 0.1 * predicted.norm() + 3e-3)  // 3 mm: where the solve stops
            << "cauchy " << cauchy << ", panorama " << p << ", axis " << axis << ": moved " << actual.transpose()
            << ", predicted " << predicted.transpose();
      }
    }
    EXPECT_LT((sum.topLeftCorner<2, 2>() - Eigen::Matrix2d::Identity()).norm(), 0.1) << "cauchy " << cauchy << "\n"
                                                                                      << sum;
  }
  // A bundle with its panoramas held has no such derivative.
  BundleOptions fixed = FreePanoramasWithPrior();
  fixed.fix_panoramas = true;
  const BundleResult r = InitializeAndSolve(truth.input, fixed);
  ASSERT_EQ(r.status, BundleStatus::kOk);
  for (const auto& j : r.pano_center_sensitivity) EXPECT_TRUE(j.array().isNaN().all());
}

TEST(LocalBundle, TukeyLossRejectsGrossOutliers) {
  const BundleScene scene = MakeBundleScene(100, 0.25, 14);
  // The same scene without its outlier tracks.
  BundleInput clean = scene.input;
  clean.tracks.clear();
  std::vector<Eigen::Vector3d> clean_points;
  for (size_t t = 0; t < scene.outlier.size(); ++t) {
    if (scene.outlier[t]) continue;
    clean.tracks.push_back(scene.input.tracks[t]);
    clean_points.push_back(scene.points_enu[t]);
  }
  BundleOptions options = FreePanoramasWithPrior();
  options.compute_covariance = false;
  // Graduated robustness, so that the start below is within reach.
  options.num_stages = 3;
  options.initial_scale = 8.0;
  const auto solve = [&](const BundleInput& input, const std::vector<Eigen::Vector3d>& points,
                         const BundleOptions& o) {
    // A start 0.5 m and 2 deg off, shared by both problems.
    const Eigen::Matrix3d enu_from_cam =
        Eigen::AngleAxisd(2.0 / kDegPerRad, Eigen::Vector3d(1, 2, 3).normalized()) * scene.enu_from_cam;
    const Eigen::Vector3d center = scene.center_enu + Eigen::Vector3d(0.3, -0.3, 0.3);
    return SolveLocalBundle(input, enu_from_cam, center, points, std::vector<bool>(points.size(), true), o);
  };
  const BundleResult with = solve(scene.input, scene.points_enu, options);
  const BundleResult without = solve(clean, clean_points, options);
  ASSERT_EQ(with.status, BundleStatus::kOk) << ToString(with.status);
  ASSERT_EQ(without.status, BundleStatus::kOk) << ToString(without.status);
  EXPECT_LT((with.center_enu - without.center_enu).norm(), 0.03);
  EXPECT_LT(RotationErrorDeg(with.enu_from_cam, without.enu_from_cam), 0.05);
  EXPECT_LT((with.center_enu - scene.center_enu).norm(), 0.2);

  // The same outliers under a constant too large to cut anything move the
  // phone by far more: the agreement above is the loss's doing.
  BundleOptions no_cut = options;
  no_cut.tukey_c = 1e4;
  no_cut.num_stages = 1;
  const BundleResult squared = solve(scene.input, scene.points_enu, no_cut);
  ASSERT_NE(squared.status, BundleStatus::kSolverFailed);
  EXPECT_GT((squared.center_enu - without.center_enu).norm(), 0.1);
}

TEST(LocalBundle, GraduatedRobustnessPullsInADistantStart) {
  // A start 3 deg and 1 m off puts every phone residual beyond Tukey's c at
  // the first iteration; the stages that begin wide must still find the phone.
  const BundleScene scene = MakeBundleScene(80, 0.2, 25);
  BundleOptions options;
  options.fix_panoramas = true;
  options.num_stages = 4;
  options.initial_scale = 10.0;
  const Eigen::Matrix3d enu_from_cam =
      Eigen::AngleAxisd(3.0 / kDegPerRad, Eigen::Vector3d(-2, 1, 1).normalized()) * scene.enu_from_cam;
  const Eigen::Vector3d center = scene.center_enu + Eigen::Vector3d(0.6, -0.6, 0.5);
  const BundleResult r = SolveLocalBundle(scene.input, enu_from_cam, center, scene.points_enu,
                                          std::vector<bool>(scene.points_enu.size(), true), options);
  ASSERT_EQ(r.status, BundleStatus::kOk) << ToString(r.status) << ", " << r.num_inliers << " inliers";
  EXPECT_LT((r.center_enu - scene.center_enu).norm(), 0.2);
  EXPECT_LT(RotationErrorDeg(r.enu_from_cam, scene.enu_from_cam), 0.5);
  EXPECT_GE(r.num_inliers, 60);
}

TEST(LocalBundle, TooFewTracksIsAStatus) {
  const BundleScene scene = MakeBundleScene(5, 0.0, 15);
  const BundleOptions options;  // min_inliers = 6
  const BundleInit init = InitializeLocalBundle(scene.input, options);
  EXPECT_EQ(init.status, BundleStatus::kTooFewTracks) << ToString(init.status);
  BundleResult r = SolveLocalBundle(scene.input, scene.enu_from_cam, scene.center_enu, scene.points_enu,
                                    std::vector<bool>(5, true), options);
  EXPECT_EQ(r.status, BundleStatus::kTooFewTracks) << ToString(r.status);
  EXPECT_EQ(r.num_inliers, 0);

  // Enough tracks, but only five of them valid (or in front of the phone).
  const BundleScene many = MakeBundleScene(30, 0.0, 16);
  std::vector<bool> valid(30, false);
  for (int t = 0; t < 5; ++t) valid[t] = true;
  r = SolveLocalBundle(many.input, many.enu_from_cam, many.center_enu, many.points_enu, valid, options);
  EXPECT_EQ(r.status, BundleStatus::kTooFewTracks) << ToString(r.status);
  std::vector<Eigen::Vector3d> behind = many.points_enu;
  for (int t = 5; t < 30; ++t) behind[t] = 2.0 * many.center_enu - behind[t];
  r = SolveLocalBundle(many.input, many.enu_from_cam, many.center_enu, behind,
                       std::vector<bool>(30, true), options);
  EXPECT_EQ(r.status, BundleStatus::kTooFewTracks) << ToString(r.status);

  // No panoramas at all, and tracks that name none.
  BundleInput empty = many.input;
  empty.panoramas.clear();
  for (auto& track : empty.tracks) {
    track.panoramas.clear();
    track.bearings.clear();
  }
  EXPECT_NE(InitializeLocalBundle(empty, options).status, BundleStatus::kOk);
  r = SolveLocalBundle(empty, many.enu_from_cam, many.center_enu, many.points_enu, std::vector<bool>(30, true),
                       options);
  EXPECT_EQ(r.status, BundleStatus::kTooFewTracks) << ToString(r.status);
}

// A result that claims success must be the true pose: degenerate input may
// fail with any status, but never with kOk and an invented pose.
void ExpectNoMadeUpPose(const BundleScene& scene, const BundleResult& r, const std::string& what) {
  if (r.status != BundleStatus::kOk) return;
  EXPECT_LT((r.center_enu - scene.center_enu).norm(), 0.5)
      << what << ": ok with centre " << r.center_enu.transpose() << ", truth " << scene.center_enu.transpose();
  EXPECT_LT(RotationErrorDeg(r.enu_from_cam, scene.enu_from_cam), 2.0) << what;
}

TEST(LocalBundle, PhoneAtAPanoramaCentreIsNotAMadeUpPose) {
  // One panorama at the phone's centre: no baseline, no essential matrix.
  BundleScene scene = MakeBundleScene(60, 0.0, 17);
  PanoPose pose = scene.input.panoramas[1];
  pose.center_enu = scene.center_enu;
  scene.input.panoramas = {pose};
  for (size_t t = 0; t < scene.input.tracks.size(); ++t) {
    scene.input.tracks[t].panoramas = {0};
    scene.input.tracks[t].bearings = {Bearing(pose, scene.points_enu[t])};
  }
  for (const bool fix : {true, false}) {
    BundleOptions options = fix ? BundleOptions() : FreePanoramasWithPrior();
    options.fix_panoramas = fix;
    const std::string what = std::string("fix_panoramas=") + (fix ? "true" : "false");
    BundleResult r = InitializeAndSolve(scene.input, options);
    ExpectNoMadeUpPose(scene, r, what + ", status " + ToString(r.status));
    // From a start 0.4 m off.
    r = SolveLocalBundle(scene.input, scene.enu_from_cam, scene.center_enu + Eigen::Vector3d(0.3, 0.3, 0.0),
                         scene.points_enu, std::vector<bool>(60, true), options);
    ExpectNoMadeUpPose(scene, r, what + " from near the truth, status " + ToString(r.status));
  }
}

// Every track's pixel at the principal point.
BundleScene MakeIdenticalPixelScene() {
  BundleScene scene = MakeBundleScene(60, 0.0, 18);
  for (auto& track : scene.input.tracks) track.pixel = Eigen::Vector2d(320.0, 240.0);
  return scene;
}

TEST(LocalBundle, IdenticalPixelsAreNotASuccess) {
  const BundleScene scene = MakeIdenticalPixelScene();
  for (const BundleOptions& options : {BundleOptions(), FreePanoramasWithPrior()}) {
    const BundleResult r = InitializeAndSolve(scene.input, options);
    EXPECT_NE(r.status, BundleStatus::kOk) << r.num_inliers << " inliers, centre " << r.center_enu.transpose();
  }
}

TEST(LocalBundle, IdenticalPixelsAreNotASuccessFromAGivenStart) {
  // The same pixels from the true pose and points, as an EKF prediction
  // would start it, with the graduated Tukey constants.
  const BundleScene scene = MakeIdenticalPixelScene();
  for (BundleOptions options : {BundleOptions(), FreePanoramasWithPrior()}) {
    options.num_stages = 3;
    options.initial_scale = 8.0;
    const BundleResult r = SolveLocalBundle(scene.input, scene.enu_from_cam, scene.center_enu, scene.points_enu,
                                            std::vector<bool>(60, true), options);
    EXPECT_NE(r.status, BundleStatus::kOk)
        << r.num_inliers << " inliers, centre " << r.center_enu.transpose() << ", truth "
        << scene.center_enu.transpose();
  }
}

// Every point on one horizontal line of the right facade: the phone may turn
// rigidly about that line without changing a residual.
BundleScene MakeCollinearScene() {
  BundleScene scene = MakeBundleScene(40, 0.0, 19);
  const Camera& cam = scene.input.camera;
  std::mt19937 rng(20);
  std::normal_distribution<double> noise(0.0, 0.5);
  for (size_t t = 0; t < scene.points_enu.size(); ++t) {
    const Eigen::Vector3d point(9.0, 15.0 + 1.0 * t, 4.0);
    const Eigen::Vector3d pc = scene.enu_from_cam.transpose() * (point - scene.center_enu);
    BundleTrack& track = scene.input.tracks[t];
    track.pixel = Eigen::Vector2d(cam.fx * pc.x() / pc.z() + cam.cx, cam.fy * pc.y() / pc.z() + cam.cy) +
                  Eigen::Vector2d(noise(rng), noise(rng));
    for (size_t k = 0; k < track.panoramas.size(); ++k) {
      track.bearings[k] = Bearing(scene.input.panoramas[track.panoramas[k]], point);
    }
    scene.points_enu[t] = point;
  }
  return scene;
}

TEST(LocalBundle, CollinearPointsAreNotASuccess) {
  const BundleScene scene = MakeCollinearScene();
  BundleOptions options;
  options.fix_panoramas = true;
  const BundleResult r = InitializeAndSolve(scene.input, options);
  EXPECT_NE(r.status, BundleStatus::kOk) << r.num_inliers << " inliers, centre " << r.center_enu.transpose()
                                         << ", covariance_ok " << r.covariance_ok;
}

TEST(LocalBundle, CollinearPointsAreNotASuccessFromAGivenStart) {
  const BundleScene scene = MakeCollinearScene();
  BundleOptions options;
  options.fix_panoramas = true;
  const BundleResult r = SolveLocalBundle(scene.input, scene.enu_from_cam, scene.center_enu, scene.points_enu,
                                          std::vector<bool>(40, true), options);
  EXPECT_NE(r.status, BundleStatus::kOk)
      << r.num_inliers << " inliers, centre " << r.center_enu.transpose() << ", truth "
      << scene.center_enu.transpose() << ", rotation error " << RotationErrorDeg(r.enu_from_cam, scene.enu_from_cam)
      << " deg";
}

TEST(LocalBundle, AllOutliersIsNotASuccess) {
  // Every pixel a gross outlier; the panoramas still agree on the points.
  const BundleScene scene = MakeBundleScene(60, 1.0, 21);
  for (const BundleOptions& options : {BundleOptions(), FreePanoramasWithPrior()}) {
    BundleResult r = InitializeAndSolve(scene.input, options);
    EXPECT_NE(r.status, BundleStatus::kOk) << r.num_inliers << " inliers, centre " << r.center_enu.transpose();
    // Nor from the true pose and points.
    r = SolveLocalBundle(scene.input, scene.enu_from_cam, scene.center_enu, scene.points_enu,
                         std::vector<bool>(60, true), options);
    EXPECT_NE(r.status, BundleStatus::kOk) << r.num_inliers << " inliers";
    EXPECT_LT(r.num_inliers, options.min_inliers);
  }
  // Random bearings as well.
  BundleScene noise = MakeBundleScene(60, 1.0, 22);
  std::mt19937 rng(23);
  std::normal_distribution<double> n01(0.0, 1.0);
  for (auto& track : noise.input.tracks) {
    for (auto& b : track.bearings) b = Eigen::Vector3d(n01(rng), n01(rng), n01(rng)).normalized();
  }
  const BundleResult r = InitializeAndSolve(noise.input, BundleOptions());
  EXPECT_NE(r.status, BundleStatus::kOk) << r.num_inliers << " inliers";
}

TEST(LocalBundle, RunsAreBitIdentical) {
  const BundleScene scene = MakeBundleScene(80, 0.2, 24);
  const BundleOptions options = FreePanoramasWithPrior();
  const BundleInit a = InitializeLocalBundle(scene.input, options);
  const BundleInit b = InitializeLocalBundle(scene.input, options);
  ASSERT_EQ(a.status, BundleStatus::kOk);
  EXPECT_EQ(a.reference_panorama, b.reference_panorama);
  EXPECT_EQ(a.enu_from_cam, b.enu_from_cam);
  EXPECT_EQ(a.center_enu, b.center_enu);
  EXPECT_EQ(a.points_enu, b.points_enu);
  EXPECT_EQ(a.valid, b.valid);
  EXPECT_EQ(a.pair_inliers, b.pair_inliers);
  EXPECT_EQ(a.observation_used, b.observation_used);
  const BundleResult ra = SolveLocalBundle(scene.input, a.enu_from_cam, a.center_enu, a.points_enu, a.valid, options,
                                           a.observation_used);
  const BundleResult rb = SolveLocalBundle(scene.input, b.enu_from_cam, b.center_enu, b.points_enu, b.valid, options,
                                           b.observation_used);
  ASSERT_EQ(ra.status, BundleStatus::kOk);
  EXPECT_EQ(ra.status, rb.status);
  EXPECT_EQ(ra.enu_from_cam, rb.enu_from_cam);
  EXPECT_EQ(ra.center_enu, rb.center_enu);
  EXPECT_EQ(ra.points_enu, rb.points_enu);
  EXPECT_EQ(ra.pano_deltas, rb.pano_deltas);
  EXPECT_EQ(ra.inlier, rb.inlier);
  EXPECT_EQ(ra.pano_inliers, rb.pano_inliers);
  EXPECT_EQ(ra.iterations, rb.iterations);
  EXPECT_EQ(ra.initial_cost, rb.initial_cost);
  EXPECT_EQ(ra.final_cost, rb.final_cost);
  EXPECT_EQ(ra.rms_reprojection_px, rb.rms_reprojection_px);
  ASSERT_TRUE(ra.covariance_ok && rb.covariance_ok);
  // Bit-identical covariances are asserted in CovarianceIsBitIdentical.
  EXPECT_LT((ra.center_covariance - rb.center_covariance).norm(), 1e-12 * ra.center_covariance.norm());
  // A different RANSAC seed may keep other panorama observations but still
  // finds the phone.
  BundleOptions reseeded = options;
  reseeded.seed = 99;
  const BundleResult rc = InitializeAndSolve(scene.input, reseeded);
  ASSERT_EQ(rc.status, BundleStatus::kOk);
  EXPECT_LT((rc.center_enu - scene.center_enu).norm(), 0.2);
}

TEST(LocalBundle, CovarianceIsBitIdentical) {
  const BundleScene scene = MakeBundleScene(80, 0.2, 24);
  const BundleOptions options = FreePanoramasWithPrior();
  const BundleInit init = InitializeLocalBundle(scene.input, options);
  ASSERT_EQ(init.status, BundleStatus::kOk);
  const auto solve = [&] {
    return SolveLocalBundle(scene.input, init.enu_from_cam, init.center_enu, init.points_enu, init.valid, options,
                            init.observation_used);
  };
  const BundleResult first = solve();
  ASSERT_TRUE(first.covariance_ok);
  for (int run = 0; run < 12; ++run) {
    const BundleResult again = solve();
    ASSERT_EQ(again.center_enu, first.center_enu) << run;
    EXPECT_EQ(again.center_covariance, first.center_covariance) << run;
  }
}

TEST(LocalBundle, FixedPoseStartFromPanoramaTriangulationAndPnp) {
  BundleOptions options;
  options.fix_panoramas = true;
  const BundleScene scene = MakeBundleScene(80, 0.2, 11);
  const BundleInit init = InitializeFromPanoramas(scene.input, options);
  ASSERT_EQ(init.status, BundleStatus::kOk) << ToString(init.status);
  EXPECT_LT((init.center_enu - scene.center_enu).norm(), 0.2);
  EXPECT_LT(RotationErrorDeg(init.enu_from_cam, scene.enu_from_cam), 0.5);
  EXPECT_TRUE(init.observation_used.empty());
  int inliers = 0, outliers_kept = 0;
  std::vector<double> point_errors;
  for (size_t t = 0; t < init.valid.size(); ++t) {
    if (!init.valid[t]) continue;
    ++inliers;
    outliers_kept += scene.outlier[t];
    point_errors.push_back((init.points_enu[t] - scene.points_enu[t]).norm());
  }
  EXPECT_GT(inliers, 50);
  std::nth_element(point_errors.begin(), point_errors.begin() + point_errors.size() / 2, point_errors.end());
  EXPECT_LT(point_errors[point_errors.size() / 2], 0.2);
  EXPECT_EQ(outliers_kept, 0);
  const BundleResult r = SolveLocalBundle(scene.input, init.enu_from_cam, init.center_enu, init.points_enu,
                                          init.valid, options);
  ASSERT_EQ(r.status, BundleStatus::kOk) << ToString(r.status);
  EXPECT_LT((r.center_enu - scene.center_enu).norm(), 0.2);

  BundleInput few = scene.input;
  few.tracks.resize(5);
  EXPECT_EQ(InitializeFromPanoramas(few, options).status, BundleStatus::kTooFewTracks);
}

}  // namespace
// A start far outside the phone prior's gate is not used: with the true pose
// 40 m from a prior of sigma 5 m (gate 3.72 sigma = 18.6 m) neither
// initialisation gives a start; within the gate, with the gate off or
// without a prior both do.
TEST(LocalBundle, StartsOutsideThePriorGateAreNotUsed) {
  BundleScene scene = MakeBundleScene(80, 0.2, 11);
  BundleOptions fixed;
  fixed.fix_panoramas = true;
  const BundleOptions free = FreePanoramasWithPrior();
  const auto statuses = [&](const Eigen::Vector3d& prior_offset, double sigma_m, double gate) {
    BundleInput input = scene.input;
    input.prior_center_enu = scene.center_enu + prior_offset;
    input.prior_position_sigma_m = sigma_m;
    BundleOptions f = fixed, b = free;
    f.max_start_prior_sigmas = b.max_start_prior_sigmas = gate;
    return std::make_pair(InitializeFromPanoramas(input, f).status, InitializeLocalBundle(input, b).status);
  };
  const auto failed = std::make_pair(BundleStatus::kInitializationFailed, BundleStatus::kInitializationFailed);
  const auto ok = std::make_pair(BundleStatus::kOk, BundleStatus::kOk);
  EXPECT_EQ(statuses(Eigen::Vector3d(40.0, 0.0, 0.0), 5.0, 3.72), failed);
  EXPECT_EQ(statuses(Eigen::Vector3d(0.0, -30.0, 0.0), 5.0, 3.72), failed);
  EXPECT_EQ(statuses(Eigen::Vector3d(10.0, 0.0, 0.0), 5.0, 3.72), ok);
  EXPECT_EQ(statuses(Eigen::Vector3d(40.0, 0.0, 0.0), 5.0, 0.0), ok);
  EXPECT_EQ(statuses(Eigen::Vector3d(40.0, 0.0, 0.0), 0.0, 3.72), ok);
  // Height does not count: the prior constrains east and north only.
  EXPECT_EQ(statuses(Eigen::Vector3d(0.0, 0.0, 40.0), 5.0, 3.72), ok);
}

}  // namespace gsvloc
