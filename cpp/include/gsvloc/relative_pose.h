// The relative pose of two views from an essential matrix: the 8-point
// algorithm, the Sampson error and a seeded RANSAC over 8-point samples.
//
// Convention: correspondences are normalised homogeneous coordinates
// (x, y, 1) of view 1 and view 2 with x2^T E x1 = 0.
#ifndef GSVLOC_RELATIVE_POSE_H_
#define GSVLOC_RELATIVE_POSE_H_

#include <random>
#include <vector>

#include <Eigen/Core>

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

}  // namespace gsvloc

#endif  // GSVLOC_RELATIVE_POSE_H_
