#include "gsvloc/triangulation.h"

#include <ceres/ceres.h>

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include <Eigen/Dense>

#include "gsvloc/cost_functions.h"

namespace gsvloc {

Eigen::Vector3d LeastSquaresMidpoint(const std::vector<Eigen::Vector3d>& centers,
                                     const std::vector<Eigen::Vector3d>& rays) {
  Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < rays.size(); ++i) {
    const Eigen::Matrix3d proj = Eigen::Matrix3d::Identity() - rays[i] * rays[i].transpose();
    a += proj;
    b += proj * centers[i];
  }
  return a.ldlt().solve(b);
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
  if (max_iterations < 1 || max_iterations > 1000) {
    if (error != nullptr) *error = "max_iterations must be in [1, 1000]";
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

  std::vector<Eigen::Vector3d> centers(n);
  for (int i = 0; i < n; ++i) centers[i] = poses[i].center_enu;
  Eigen::Vector3d point = LeastSquaresMidpoint(centers, rays);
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

}  // namespace gsvloc
