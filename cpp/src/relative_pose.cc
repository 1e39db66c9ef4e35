#include "gsvloc/relative_pose.h"

#include "gsvloc/interrupt.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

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

namespace {

constexpr int kLmMaxIterations = 30;

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0.0, -v.z(), v.y(), v.z(), 0.0, -v.x(), -v.y(), v.x(), 0.0;
  return m;
}

Eigen::Matrix3d ExpSo3(const Eigen::Vector3d& w) {
  const double angle = w.norm();
  if (angle == 0.0) return Eigen::Matrix3d::Identity();
  return Eigen::AngleAxisd(angle, w / angle).toRotationMatrix();
}

// The epipolar residual rb^T E ra, its Sampson denominator in pixels^-2, E ra and E^T rb.
struct Sampson {
  double numerator, denominator;
  Eigen::Vector3d ea, eb;
};

Sampson Evaluate(const Eigen::Matrix3d& e, const Eigen::Vector3d& ra, const Eigen::Vector3d& rb,
                 const Eigen::Vector2d& inv_focal) {
  Sampson s;
  s.ea = e * ra;
  s.eb = e.transpose() * rb;
  s.numerator = rb.dot(s.ea);
  s.denominator = std::max((s.ea.head<2>().cwiseProduct(inv_focal)).squaredNorm() +
                               (s.eb.head<2>().cwiseProduct(inv_focal)).squaredNorm(),
                           1e-300);
  return s;
}

// Levenberg-Marquardt on the Sampson distances of the tracks `subset` over
// R <- Exp(w) R and t <- normalise(t + B d).
void LeastSquares(const std::vector<Eigen::Vector3d>& rays_a, const std::vector<Eigen::Vector3d>& rays_b,
                  const std::vector<int>& subset, const Eigen::Vector2d& inv_focal, Eigen::Matrix3d* rotation,
                  Eigen::Vector3d* translation) {
  const int n = static_cast<int>(subset.size());
  const Eigen::Vector2d w2 = inv_focal.cwiseProduct(inv_focal);
  Eigen::VectorXd residual(n);
  Eigen::Matrix<double, Eigen::Dynamic, 5> jacobian(n, 5);
  Eigen::Vector3d basis[2];
  const auto cost_of = [&](const Eigen::Matrix3d& r, const Eigen::Vector3d& t) {
    const Eigen::Matrix3d e = Skew(t) * r;
    double cost = 0.0;
    for (int i = 0; i < n; ++i) {
      const Sampson s = Evaluate(e, rays_a[subset[i]], rays_b[subset[i]], inv_focal);
      cost += s.numerator * s.numerator / s.denominator;
    }
    return cost;
  };
  const auto linearise = [&](const Eigen::Matrix3d& r, const Eigen::Vector3d& t) {
    const Eigen::Vector3d helper = std::abs(t.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
    basis[0] = t.cross(helper).normalized();
    basis[1] = t.cross(basis[0]);
    // dE of each parameter: [t]x [e_k]x R for the rotation, [b_j]x R for the translation.
    Eigen::Matrix3d generators[5];
    for (int k = 0; k < 3; ++k) generators[k] = Skew(t) * Skew(Eigen::Vector3d::Unit(k)) * r;
    for (int j = 0; j < 2; ++j) generators[3 + j] = Skew(basis[j]) * r;
    const Eigen::Matrix3d e = Skew(t) * r;
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d& ra = rays_a[subset[i]];
      const Eigen::Vector3d& rb = rays_b[subset[i]];
      const Sampson s = Evaluate(e, ra, rb, inv_focal);
      const double root = std::sqrt(s.denominator);
      residual[i] = s.numerator / root;
      const Eigen::Vector2d wa = s.ea.head<2>().cwiseProduct(w2);
      const Eigen::Vector2d wb = s.eb.head<2>().cwiseProduct(w2);
      const double ratio = s.numerator / (s.denominator * root);
      for (int k = 0; k < 5; ++k) {
        const Eigen::Vector3d ga = generators[k] * ra;
        const Eigen::Vector3d gb = generators[k].transpose() * rb;
        const double d_numerator = rb.dot(ga);
        const double d_denominator = 2.0 * (ga.head<2>().dot(wa) + gb.head<2>().dot(wb));
        jacobian(i, k) = d_numerator / root - 0.5 * ratio * d_denominator;
      }
    }
  };
  Eigen::Matrix3d r = *rotation;
  Eigen::Vector3d t = *translation;
  linearise(r, t);
  double cost = residual.squaredNorm();
  double damping = 1e-3;
  for (int iteration = 0; iteration < kLmMaxIterations; ++iteration) {
    const Eigen::Matrix<double, 5, 5> normal = jacobian.transpose() * jacobian;
    const Eigen::Matrix<double, 5, 1> gradient = jacobian.transpose() * residual;
    Eigen::Matrix<double, 5, 5> damped = normal;
    damped.diagonal() += damping * (normal.diagonal().array() + 1e-12).matrix();
    const Eigen::Matrix<double, 5, 1> step = -damped.partialPivLu().solve(gradient);
    if (!step.allFinite()) break;
    const Eigen::Matrix3d r_new = ExpSo3(step.head<3>()) * r;
    const Eigen::Vector3d t_new = (t + basis[0] * step[3] + basis[1] * step[4]).normalized();
    const double cost_new = cost_of(r_new, t_new);
    if (cost_new < cost) {
      const bool converged = cost - cost_new <= 1e-10 * cost;
      r = r_new;
      t = t_new;
      cost = cost_new;
      damping = std::max(damping / 10.0, 1e-12);
      if (converged) break;
      linearise(r, t);
    } else {
      damping *= 10.0;
      if (damping > 1e12) break;
    }
  }
  *rotation = r;
  *translation = t;
}

Eigen::Vector3d Ray(const Camera& camera, const Eigen::Vector2d& xy) {
  return Eigen::Vector3d((xy.x() - camera.cx) / camera.fx, (xy.y() - camera.cy) / camera.fy, 1.0);
}

}  // namespace

double SampsonDistanceSqPx(const Eigen::Matrix3d& e, const Camera& camera, const Eigen::Vector2d& xy_a,
                           const Eigen::Vector2d& xy_b) {
  const Sampson s =
      Evaluate(e, Ray(camera, xy_a), Ray(camera, xy_b), Eigen::Vector2d(1.0 / camera.fx, 1.0 / camera.fy));
  return s.numerator * s.numerator / s.denominator;
}

RefinedMotion RefineRelativeMotion(const Eigen::Matrix3d& rotation, const Eigen::Vector3d& translation,
                                   const std::vector<Eigen::Vector2d>& xy_a,
                                   const std::vector<Eigen::Vector2d>& xy_b, const Camera& camera,
                                   double max_error_px, int max_rounds) {
  if (xy_a.size() != xy_b.size()) {
    std::ostringstream msg;
    msg << "RefineRelativeMotion: xy_a and xy_b must have the same size (got " << xy_a.size() << " and "
        << xy_b.size() << ")";
    throw std::invalid_argument(msg.str());
  }
  if (!rotation.allFinite() || !translation.allFinite() || !(translation.norm() > 0.0)) {
    throw std::invalid_argument("RefineRelativeMotion: the rotation and a non-zero translation must be finite");
  }
  if (!(max_error_px > 0.0) || max_rounds < 0) {
    throw std::invalid_argument("RefineRelativeMotion: max_error_px must be > 0 and max_rounds >= 0");
  }
  if (!(camera.fx > 0.0 && camera.fy > 0.0 && std::isfinite(camera.fx) && std::isfinite(camera.fy) &&
        std::isfinite(camera.cx) && std::isfinite(camera.cy))) {
    throw std::invalid_argument("RefineRelativeMotion: the camera's focal lengths must be finite and > 0, and its "
                                "principal point finite");
  }
  const int n = static_cast<int>(xy_a.size());
  std::vector<Eigen::Vector3d> rays_a(n), rays_b(n);
  for (int i = 0; i < n; ++i) {
    if (!xy_a[i].allFinite() || !xy_b[i].allFinite()) {
      throw std::invalid_argument("RefineRelativeMotion: the pixels must be finite");
    }
    rays_a[i] = Ray(camera, xy_a[i]);
    rays_b[i] = Ray(camera, xy_b[i]);
  }
  const Eigen::Vector2d inv_focal(1.0 / camera.fx, 1.0 / camera.fy);
  const double threshold2 = max_error_px * max_error_px;
  std::vector<double> d2(n);
  const auto score = [&](const Eigen::Matrix3d& r, const Eigen::Vector3d& t, std::vector<bool>* inliers) {
    const Eigen::Matrix3d e = Skew(t) * r;
    double total = 0.0;
    inliers->assign(n, false);
    for (int i = 0; i < n; ++i) {
      const Sampson s = Evaluate(e, rays_a[i], rays_b[i], inv_focal);
      d2[i] = s.numerator * s.numerator / s.denominator;
      total += std::min(d2[i], threshold2);
      (*inliers)[i] = d2[i] <= threshold2;
    }
    return total;
  };
  RefinedMotion start;
  start.rotation = rotation;
  start.translation = translation.normalized();
  const double start_score = score(start.rotation, start.translation, &start.inliers);
  RefinedMotion out = start;
  double out_score = start_score;
  std::vector<bool> selected;
  for (int round = 0; round < max_rounds; ++round) {
    std::vector<int> subset;
    for (int i = 0; i < n; ++i) {
      if (out.inliers[i]) subset.push_back(i);
    }
    if (subset.size() < 5) break;
    LeastSquares(rays_a, rays_b, subset, inv_focal, &out.rotation, &out.translation);
    out_score = score(out.rotation, out.translation, &selected);
    if (selected == out.inliers) break;
    out.inliers = selected;
  }
  if (!(out_score <= start_score)) return start;
  return out;
}

}  // namespace gsvloc
