// The relative pose of two views from an essential matrix: the 8-point
// algorithm, the Sampson error, a seeded RANSAC over 8-point samples and the
// refinement of a calibrated relative motion on all its inliers.
//
// Convention: correspondences are normalised homogeneous coordinates
// (x, y, 1) of view 1 and view 2 with x2^T E x1 = 0.
#ifndef GSVLOC_RELATIVE_POSE_H_
#define GSVLOC_RELATIVE_POSE_H_

#include <random>
#include <vector>

#include <Eigen/Core>

#include "gsvloc/camera.h"

namespace gsvloc {

// Essential matrix from the >= 8 correspondences x1[i], x2[i] for i in idx:
// the null vector of the stacked epipolar constraints, projected onto the
// essential manifold (singular values 1, 1, 0). False when it is not finite.
bool EightPointEssential(const std::vector<Eigen::Vector3d>& x1, const std::vector<Eigen::Vector3d>& x2,
                         const std::vector<int>& idx, Eigen::Matrix3d* e);

// Squared Sampson error of a correspondence under `e`, in the units of the
// normalised coordinates squared; infinity when it is undefined.
double SampsonErrorSq(const Eigen::Matrix3d& e, const Eigen::Vector3d& x1, const Eigen::Vector3d& x2);

// RANSAC over 8-point samples drawn from *rng, at most `iterations` of them
// (fewer once the inlier fraction says 99.9 % confidence is reached); a
// correspondence is an inlier when its squared Sampson error is at most
// threshold_sq. The best model is refitted on its inliers (twice, while the
// inliers do not shrink). False with fewer than 8 inliers.
bool RansacEssential(const std::vector<Eigen::Vector3d>& x1, const std::vector<Eigen::Vector3d>& x2,
                     double threshold_sq, int iterations, std::mt19937* rng, Eigen::Matrix3d* best_e,
                     std::vector<int>* best_inliers);

// A relative motion cam_b_from_cam_a (p_b = R p_a + t, |t| = 1) refined on all
// its inliers by least squares on the Sampson distances in pixels, for the
// pixels xy_a[i] in image a and xy_b[i] in image b of one pinhole camera.
// Each round selects the tracks within max_error_px of the current motion and
// runs Levenberg-Marquardt over R <- Exp(w) R and t <- normalise(t + B d)
// (5 degrees of freedom, B a basis of the tangent plane at t) on them; rounds
// stop when the inliers no longer change, after max_rounds, or with fewer than
// 5 inliers. The start comes back, with its inliers, when it scores better
// than the refined motion: the sum over all tracks of the squared Sampson
// distances truncated at max_error_px^2 (RANSAC's MSAC score).
struct RefinedMotion {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::UnitZ();  // Unit length.
  std::vector<bool> inliers;  // Per track: within max_error_px of the motion returned.
};

// The squared Sampson distance, in pixels^2, of track i under the essential
// matrix e (x_b^T E x_a = 0 in normalised coordinates).
double SampsonDistanceSqPx(const Eigen::Matrix3d& e, const Camera& camera, const Eigen::Vector2d& xy_a,
                           const Eigen::Vector2d& xy_b);

// Throws std::invalid_argument for sizes that differ, a non-finite input, a
// zero translation, max_error_px <= 0 or max_rounds < 0.
RefinedMotion RefineRelativeMotion(const Eigen::Matrix3d& rotation, const Eigen::Vector3d& translation,
                                   const std::vector<Eigen::Vector2d>& xy_a,
                                   const std::vector<Eigen::Vector2d>& xy_b, const Camera& camera,
                                   double max_error_px, int max_rounds);

}  // namespace gsvloc

#endif  // GSVLOC_RELATIVE_POSE_H_
