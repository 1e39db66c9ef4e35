#include "gsvloc/relative_pose.h"

#include "gsvloc/interrupt.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Dense>

namespace gsvloc {

bool EightPointEssential(const std::vector<Eigen::Vector3d>& x1, const std::vector<Eigen::Vector3d>& x2,
                         const std::vector<int>& idx, Eigen::Matrix3d* e) {
  Eigen::Matrix<double, 9, 9> ata = Eigen::Matrix<double, 9, 9>::Zero();
  for (const int i : idx) {
    Eigen::Matrix<double, 9, 1> row;
    for (int a = 0; a < 3; ++a) {
      for (int b = 0; b < 3; ++b) row[3 * a + b] = x2[i][a] * x1[i][b];
    }
    ata += row * row.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 9, 9>> eig(ata);
  if (eig.info() != Eigen::Success) return false;
  const Eigen::Matrix<double, 9, 1> v = eig.eigenvectors().col(0);
  Eigen::Matrix3d f;
  f << v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8];
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(f, Eigen::ComputeFullU | Eigen::ComputeFullV);
  *e = svd.matrixU() * Eigen::Vector3d(1.0, 1.0, 0.0).asDiagonal() * svd.matrixV().transpose();
  return e->allFinite();
}

double SampsonErrorSq(const Eigen::Matrix3d& e, const Eigen::Vector3d& x1, const Eigen::Vector3d& x2) {
  const Eigen::Vector3d ex1 = e * x1;
  const Eigen::Vector3d etx2 = e.transpose() * x2;
  const double c = x2.dot(ex1);
  const double d = ex1.x() * ex1.x() + ex1.y() * ex1.y() + etx2.x() * etx2.x() + etx2.y() * etx2.y();
  return d > 0.0 ? c * c / d : std::numeric_limits<double>::infinity();
}

bool RansacEssential(const std::vector<Eigen::Vector3d>& x1, const std::vector<Eigen::Vector3d>& x2,
                     double threshold_sq, int iterations, std::mt19937* rng, Eigen::Matrix3d* best_e,
                     std::vector<int>* best_inliers) {
  const int n = static_cast<int>(x1.size());
  best_inliers->clear();
  std::vector<int> sample(8), inliers;
  std::uniform_int_distribution<int> pick(0, n - 1);
  int needed = iterations;
  for (int it = 0; it < needed && it < iterations; ++it) {
    ThrowIfInterrupted("essential matrix RANSAC");
    for (int k = 0; k < 8; ++k) {
      int j;
      do {
        j = pick(*rng);
      } while (std::find(sample.begin(), sample.begin() + k, j) != sample.begin() + k);
      sample[k] = j;
    }
    Eigen::Matrix3d e;
    if (!EightPointEssential(x1, x2, sample, &e)) continue;
    inliers.clear();
    for (int i = 0; i < n; ++i) {
      if (SampsonErrorSq(e, x1[i], x2[i]) <= threshold_sq) inliers.push_back(i);
    }
    if (inliers.size() > best_inliers->size()) {
      *best_inliers = inliers;
      *best_e = e;
      const double w = static_cast<double>(inliers.size()) / n;
      const double p_fail = 1.0 - std::pow(w, 8);
      if (p_fail <= 1e-12) break;
      // p_fail rounds to 1 for tiny inlier fractions: keep the full budget.
      const double n_needed = p_fail < 1.0 ? std::log(1e-3) / std::log(p_fail) : iterations;
      needed = n_needed < iterations ? static_cast<int>(std::ceil(n_needed)) : iterations;
    }
  }
  if (best_inliers->size() < 8) return false;
  for (int refit = 0; refit < 2; ++refit) {
    Eigen::Matrix3d e;
    if (!EightPointEssential(x1, x2, *best_inliers, &e)) break;
    inliers.clear();
    for (int i = 0; i < n; ++i) {
      if (SampsonErrorSq(e, x1[i], x2[i]) <= threshold_sq) inliers.push_back(i);
    }
    if (inliers.size() < best_inliers->size()) break;
    *best_inliers = inliers;
    *best_e = e;
  }
  return true;
}

}  // namespace gsvloc
