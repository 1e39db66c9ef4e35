#include "gsvloc/bundle.h"

#include <ceres/ceres.h>

#include <cmath>
#include <sstream>
#include <stdexcept>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

namespace gsvloc {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

// Angular error of a point seen along `bearing` from a fixed panorama.
struct FixedPanoBearingCost {
  FixedPanoBearingCost(const PanoPose& pose, const Eigen::Vector3d& bearing)
      : pano_from_enu(pose.enu_from_pano.conjugate().toRotationMatrix()),
        center(pose.center_enu),
        bearing(bearing),
        tangent(TangentBasis(bearing)) {}

  template <typename T>
  bool operator()(const T* point, T* residual) const {
    const Eigen::Matrix<T, 3, 1> p(point[0], point[1], point[2]);
    const Eigen::Matrix<T, 3, 1> direction = pano_from_enu.cast<T>() * (p - center.cast<T>());
    AngularResidual<T>(direction, bearing, tangent, residual);
    return true;
  }

  const Eigen::Matrix3d pano_from_enu;
  const Eigen::Vector3d center;
  const Eigen::Vector3d bearing;
  const Eigen::Matrix<double, 3, 2> tangent;
};

}  // namespace

Eigen::Matrix<double, 3, 2> TangentBasis(const Eigen::Vector3d& bearing) {
  // Cross with the axis least aligned with the bearing for a stable basis.
  Eigen::Vector3d axis = Eigen::Vector3d::Zero();
  int smallest = 0;
  bearing.cwiseAbs().minCoeff(&smallest);
  axis[smallest] = 1.0;
  const Eigen::Vector3d e1 = bearing.cross(axis).normalized();
  const Eigen::Vector3d e2 = bearing.cross(e1);
  Eigen::Matrix<double, 3, 2> basis;
  basis << e1, e2;
  return basis;
}

const char* ToString(TriangulationStatus status) {
  switch (status) {
    case TriangulationStatus::kOk: return "ok";
    case TriangulationStatus::kTooFewRays: return "too_few_rays";
    case TriangulationStatus::kLowParallax: return "low_parallax";
    case TriangulationStatus::kBehind: return "behind";
    case TriangulationStatus::kNotConverged: return "not_converged";
  }
  return "unknown";
}

bool TriangulationOptions::Check(std::string* error) const {
  if (!std::isfinite(min_parallax_deg) || min_parallax_deg < 0.0 || min_parallax_deg >= 180.0) {
    if (error != nullptr) *error = "min_parallax_deg must be in [0, 180)";
    return false;
  }
  if (max_iterations < 1) {
    if (error != nullptr) *error = "max_iterations must be >= 1";
    return false;
  }
  return true;
}

Triangulation TriangulateFromPanoramas(const std::vector<PanoPose>& poses,
                                       const std::vector<Eigen::Vector3d>& bearings,
                                       const TriangulationOptions& options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("triangulate_from_panoramas: " + error);
  if (poses.size() != bearings.size()) {
    std::ostringstream msg;
    msg << "triangulate_from_panoramas: poses and bearings must have equal lengths (got " << poses.size()
        << " and " << bearings.size() << ")";
    throw std::invalid_argument(msg.str());
  }
  for (size_t i = 0; i < poses.size(); ++i) {
    if (!poses[i].center_enu.allFinite() || !poses[i].enu_from_pano.coeffs().allFinite() ||
        std::abs(poses[i].enu_from_pano.norm() - 1.0) > 1e-6) {
      std::ostringstream msg;
      msg << "triangulate_from_panoramas: poses[" << i << "] must be finite with a unit quaternion";
      throw std::invalid_argument(msg.str());
    }
    if (!bearings[i].allFinite() || std::abs(bearings[i].norm() - 1.0) > 1e-6) {
      std::ostringstream msg;
      msg << "triangulate_from_panoramas: bearings[" << i << "] must be a finite unit vector";
      throw std::invalid_argument(msg.str());
    }
  }
  Triangulation result;
  const int n = static_cast<int>(poses.size());
  if (n < 2) return result;

  // Rays in ENU, and the largest angle between two of them.
  std::vector<Eigen::Vector3d> rays(n);
  for (int i = 0; i < n; ++i) rays[i] = poses[i].enu_from_pano * bearings[i];
  double max_angle = 0.0;
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      max_angle = std::max(max_angle, std::atan2(rays[i].cross(rays[j]).norm(), rays[i].dot(rays[j])));
    }
  }
  result.parallax_deg = max_angle * kRadToDeg;
  if (result.parallax_deg < options.min_parallax_deg) {
    result.status = TriangulationStatus::kLowParallax;
    return result;
  }

  // Least-squares midpoint: sum (I - r r^T) (X - c) = 0.
  Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (int i = 0; i < n; ++i) {
    const Eigen::Matrix3d proj = Eigen::Matrix3d::Identity() - rays[i] * rays[i].transpose();
    a += proj;
    b += proj * poses[i].center_enu;
  }
  Eigen::Vector3d point = a.ldlt().solve(b);
  if (!point.allFinite()) {
    result.status = TriangulationStatus::kLowParallax;
    return result;
  }

  ceres::Problem problem;
  for (int i = 0; i < n; ++i) {
    problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<FixedPanoBearingCost, 2, 3>(new FixedPanoBearingCost(poses[i], bearings[i])),
        nullptr, point.data());
  }
  ceres::Solver::Options solver;
  solver.linear_solver_type = ceres::DENSE_QR;
  solver.max_num_iterations = options.max_iterations;
  solver.num_threads = 1;
  solver.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(solver, &problem, &summary);
  if (!summary.IsSolutionUsable() || !point.allFinite()) {
    result.status = TriangulationStatus::kNotConverged;
    return result;
  }
  double sum_sq = 0.0;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d to_point = point - poses[i].center_enu;
    if (to_point.dot(rays[i]) <= 0.0) {
      result.status = TriangulationStatus::kBehind;
      return result;
    }
    const double angle = std::atan2(to_point.cross(rays[i]).norm(), to_point.dot(rays[i]));
    sum_sq += angle * angle;
  }
  result.point_enu = point;
  result.rms_angle_rad = std::sqrt(sum_sq / n);
  result.status = TriangulationStatus::kOk;
  return result;
}

const char* ToString(PnpStatus status) {
  switch (status) {
    case PnpStatus::kOk: return "ok";
    case PnpStatus::kTooFewPoints: return "too_few_points";
    case PnpStatus::kDegenerate: return "degenerate";
    case PnpStatus::kTooFewInliers: return "too_few_inliers";
  }
  return "unknown";
}

bool PnpOptions::Check(std::string* error) const {
  const auto fail = [error](const char* message) {
    if (error != nullptr) *error = message;
    return false;
  };
  if (!std::isfinite(ransac_threshold_px) || ransac_threshold_px <= 0.0) {
    return fail("ransac_threshold_px must be finite and > 0");
  }
  if (!(confidence > 0.0 && confidence < 1.0)) return fail("confidence must be in (0, 1)");
  if (max_iterations < 1) return fail("max_iterations must be >= 1");
  if (min_inliers < 4) return fail("min_inliers must be >= 4");
  return true;
}

PnpResult EstimateCameraPose(const std::vector<Eigen::Vector3d>& points_enu,
                             const std::vector<Eigen::Vector2d>& pixels, const Camera& camera,
                             const PnpOptions& options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("estimate_camera_pose: " + error);
  if (!camera.Check(&error)) throw std::invalid_argument("estimate_camera_pose: invalid camera: " + error);
  if (points_enu.size() != pixels.size()) {
    std::ostringstream msg;
    msg << "estimate_camera_pose: points_enu and pixels must have equal lengths (got " << points_enu.size()
        << " and " << pixels.size() << ")";
    throw std::invalid_argument(msg.str());
  }
  for (size_t i = 0; i < points_enu.size(); ++i) {
    if (!points_enu[i].allFinite() || !pixels[i].allFinite()) {
      std::ostringstream msg;
      msg << "estimate_camera_pose: correspondence " << i << " is not finite";
      throw std::invalid_argument(msg.str());
    }
  }
  PnpResult result;
  const int n = static_cast<int>(points_enu.size());
  if (n < options.min_inliers) return result;
  // Points relative to their centroid keep the solver well conditioned far
  // from the ENU origin.
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& p : points_enu) centroid += p;
  centroid /= n;
  std::vector<cv::Point3d> object(n);
  std::vector<cv::Point2d> image(n);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d p = points_enu[i] - centroid;
    object[i] = cv::Point3d(p.x(), p.y(), p.z());
    image[i] = cv::Point2d(pixels[i].x(), pixels[i].y());
  }
  const cv::Matx33d k(camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1);
  cv::Mat rvec, tvec;
  std::vector<int> inliers;
  bool found = false;
  try {
    found = cv::solvePnPRansac(object, image, k, cv::noArray(), rvec, tvec, false, options.max_iterations,
                               static_cast<float>(options.ransac_threshold_px), options.confidence, inliers,
                               cv::SOLVEPNP_EPNP);
  } catch (const cv::Exception&) {
    found = false;  // OpenCV rejects some degenerate sets by throwing
  }
  if (!found || rvec.empty() || tvec.empty()) {
    result.status = PnpStatus::kDegenerate;
    return result;
  }
  if (static_cast<int>(inliers.size()) < options.min_inliers) {
    result.status = PnpStatus::kTooFewInliers;
    result.inliers = inliers;
    return result;
  }
  std::vector<cv::Point3d> object_in;
  std::vector<cv::Point2d> image_in;
  for (const int i : inliers) {
    object_in.push_back(object[i]);
    image_in.push_back(image[i]);
  }
  cv::solvePnPRefineLM(object_in, image_in, k, cv::noArray(), rvec, tvec);
  cv::Mat rmat;
  cv::Rodrigues(rvec, rmat);
  Eigen::Matrix3d cam_from_world;
  Eigen::Vector3d t;
  cv::cv2eigen(rmat, cam_from_world);
  cv::cv2eigen(tvec, t);
  if (!cam_from_world.allFinite() || !t.allFinite()) {
    result.status = PnpStatus::kDegenerate;
    return result;
  }
  result.enu_from_cam = cam_from_world.transpose();
  result.center_enu = centroid - cam_from_world.transpose() * t;
  std::vector<cv::Point2d> projected;
  cv::projectPoints(object_in, rvec, tvec, k, cv::noArray(), projected);
  double sum_sq = 0.0;
  for (size_t i = 0; i < projected.size(); ++i) {
    const cv::Point2d d = projected[i] - image_in[i];
    sum_sq += d.dot(d);
  }
  result.rms_reprojection_px = std::sqrt(sum_sq / projected.size());
  result.inliers = inliers;
  result.status = PnpStatus::kOk;
  return result;
}

}  // namespace gsvloc
