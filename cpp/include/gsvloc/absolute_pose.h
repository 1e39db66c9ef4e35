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

struct PnpOptions {
  double ransac_threshold_px = 4.0;  // Reprojection error of an inlier, pixels.
  double confidence = 0.999;         // RANSAC confidence in (0, 1).
  int max_iterations = 1000;         // RANSAC iterations.
  int min_inliers = 6;               // Fewer inliers is a failure.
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
// (OpenCV's EPnP minimal solver) and then Levenberg-Marquardt refinement on
// the inliers. Throws std::invalid_argument on mismatched sizes, non-finite
// values or an invalid camera; bad geometry is a status.
PnpResult EstimateCameraPose(const std::vector<Eigen::Vector3d>& points_enu,
                             const std::vector<Eigen::Vector2d>& pixels, const Camera& camera,
                             const PnpOptions& options);

}  // namespace gsvloc

#endif  // GSVLOC_ABSOLUTE_POSE_H_
