// The phone camera's absolute pose from 3D-2D correspondences (PnP).
//
// Convention: points in ENU metres, pixels in OpenCV coordinates, the
// camera in OpenCV axes (camera.h); the pose is enu_from_cam and the centre.
#ifndef GSVLOC_ABSOLUTE_POSE_H_
#define GSVLOC_ABSOLUTE_POSE_H_

#include <string>
#include <vector>

#include <Eigen/Core>

#include "gsvloc/camera.h"

namespace gsvloc {

enum class PnpStatus {
  kOk,
  kTooFewPoints,   // Fewer than min_inliers correspondences.
  kDegenerateGeometry,     // RANSAC found no pose (e.g. collinear points).
  kTooFewInliers,  // A pose, but supported by fewer than min_inliers points.
};
const char* ToString(PnpStatus status);

// The RANSAC's minimal solver: P3P on 3 points (Grunert's solution) in an
// LO-MSAC loop (default), or OpenCV's solvePnPRansac with EPnP on 5 points.
enum class PnpMinimalSolver { kP3p, kEpnp };
const char* ToString(PnpMinimalSolver solver);
// Throws std::invalid_argument for an unknown name.
PnpMinimalSolver PnpMinimalSolverFromString(const std::string& name);

struct PnpOptions {
  double ransac_threshold_px = 4.0;  // Reprojection error of an inlier, pixels.
  double confidence = 0.999;         // RANSAC confidence in (0, 1): the adaptive stopping rule's.
  int max_iterations = 1000;         // RANSAC iterations at most.
  int min_inliers = 6;               // Fewer inliers is a failure.
  PnpMinimalSolver minimal_solver = PnpMinimalSolver::kP3p;
  // P3P: Gauss-Newton refits of a new best model on its inliers (local
  // optimisation), each kept only when it lowers the MSAC cost.
  int local_iterations = 3;
  unsigned int seed = 0;             // P3P sampling seed; results are deterministic.
  bool Check(std::string* error) const;
};

struct PnpResult {
  PnpStatus status = PnpStatus::kTooFewPoints;
  Eigen::Matrix3d enu_from_cam = Eigen::Matrix3d::Identity();  // OpenCV camera axes
  Eigen::Vector3d center_enu = Eigen::Vector3d::Zero();
  std::vector<int> inliers;       // Indices into the correspondences.
  double rms_reprojection_px = 0.0;  // Over the inliers, after refinement.
};

// The phone camera's pose from 3D points (ENU) and their pixels: RANSAC
// (by default LO-MSAC with 3-point samples: P3P, a Gauss-Newton refit of
// each new best model on its inliers, and the adaptive stopping rule), then
// Levenberg-Marquardt refinement on the inliers. Inlier points on a line are
// degenerate geometry (a pose about that line is undetermined). Throws
// std::invalid_argument on mismatched sizes, non-finite values or an invalid
// camera; bad geometry is a status.
PnpResult EstimateCameraPose(const std::vector<Eigen::Vector3d>& points_enu,
                             const std::vector<Eigen::Vector2d>& pixels, const Camera& camera,
                             const PnpOptions& options);

}  // namespace gsvloc

#endif  // GSVLOC_ABSOLUTE_POSE_H_
