// Triangulation of one point from panoramas whose poses are fixed, on the
// panoramas' spheres (angular error).
//
// Convention: ENU world, metres; poses and bearings as in geometry.h
// (PanoPose; unit directions in each panorama's own frame, as
// EnuDirectionFromPanoPixel(uv, W, H, 0) gives them).
#ifndef GSVLOC_TRIANGULATION_H_
#define GSVLOC_TRIANGULATION_H_

#include <string>
#include <vector>

#include <Eigen/Core>

#include "gsvloc/geometry.h"

namespace gsvloc {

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

// Least-squares midpoint of the rays centers[i] + s rays[i] (unit rays):
// the solution of sum (I - r r^T) (X - c) = 0. Not finite when the rays are
// parallel.
Eigen::Vector3d LeastSquaresMidpoint(const std::vector<Eigen::Vector3d>& centers,
                                     const std::vector<Eigen::Vector3d>& rays);

}  // namespace gsvloc

#endif  // GSVLOC_TRIANGULATION_H_
