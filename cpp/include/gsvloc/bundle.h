// Geometry of the pose stage: angular residuals on a panorama's sphere and
// triangulation of points from panoramas whose poses are fixed.
//
// Convention: ENU world, metres. A panorama's pose is enu_from_pano (its own
// frame: centre column north, row 0 zenith; see EnuFromPano in render.h)
// and its centre in ENU. Bearings are unit directions in the panorama's own
// frame, as EnuDirectionFromPanoPixel(uv, W, H, 0) gives them.
#ifndef GSVLOC_BUNDLE_H_
#define GSVLOC_BUNDLE_H_

#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "gsvloc/camera.h"

namespace gsvloc {

struct PanoPose {
  Eigen::Quaterniond enu_from_pano = Eigen::Quaterniond::Identity();
  Eigen::Vector3d center_enu = Eigen::Vector3d::Zero();
};

// The angle between an observed bearing and the direction to a point, as a
// 2-vector in the tangent plane of the bearing: its norm is the angle in
// radians (up to pi, also for points behind the bearing) and its direction
// says which way the point is off. `tangent` holds two unit vectors that
// complete the bearing to an orthonormal basis (TangentBasis()).
template <typename T>
void AngularResidual(const Eigen::Matrix<T, 3, 1>& direction, const Eigen::Vector3d& bearing,
                     const Eigen::Matrix<double, 3, 2>& tangent, T* residual) {
  using std::atan2;
  using std::sqrt;
  const T along = direction.dot(bearing.cast<T>());
  const T e1 = direction.dot(tangent.col(0).cast<T>());
  const T e2 = direction.dot(tangent.col(1).cast<T>());
  const T across = sqrt(e1 * e1 + e2 * e2 + T(1e-300));
  const T angle = atan2(across, along);
  residual[0] = e1 * angle / across;
  residual[1] = e2 * angle / across;
}

// Two unit vectors orthogonal to the unit vector `bearing` and to each other.
Eigen::Matrix<double, 3, 2> TangentBasis(const Eigen::Vector3d& bearing);

enum class TriangulationStatus {
  kOk,
  kTooFewRays,      // Fewer than two panoramas observe the point.
  kLowParallax,     // The rays are too close to parallel.
  kBehind,          // The solution lies behind a panorama that sees it.
  kNotConverged,    // The solver did not converge.
};
const char* ToString(TriangulationStatus status);

struct TriangulationOptions {
  double min_parallax_deg = 1.0;  // Largest angle between two rays must exceed this.
  int max_iterations = 50;        // Ceres iterations of the refinement.
  bool Check(std::string* error) const;
};

struct Triangulation {
  TriangulationStatus status = TriangulationStatus::kTooFewRays;
  Eigen::Vector3d point_enu = Eigen::Vector3d::Zero();
  double rms_angle_rad = 0.0;  // RMS angular error of the rays at the point.
  double parallax_deg = 0.0;   // Largest angle between two of the rays.
};

// Triangulates one point seen by panoramas with fixed, known poses, minimising
// the angular error on their spheres (Ceres, from the rays' least-squares
// midpoint). poses[i] observes bearings[i] (unit, panorama frame). Throws
// std::invalid_argument on mismatched sizes, non-finite values or
// non-unit bearings; bad geometry is a status, not an exception.
Triangulation TriangulateFromPanoramas(const std::vector<PanoPose>& poses,
                                       const std::vector<Eigen::Vector3d>& bearings,
                                       const TriangulationOptions& options);

enum class PnpStatus {
  kOk,
  kTooFewPoints,   // Fewer than min_inliers correspondences.
  kDegenerate,     // RANSAC found no pose (e.g. collinear points).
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

#endif  // GSVLOC_BUNDLE_H_
