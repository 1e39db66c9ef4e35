#include "gsvloc/bundle.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <sstream>
#include <stdexcept>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

#include "gsvloc/geometry.h"

namespace gsvloc {
namespace {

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

// Least-squares midpoint of rays centers[i] + s rays[i] (unit rays):
// sum (I - r r^T) (X - c) = 0. Not finite when the rays are parallel.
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

// ---------------------------------------------------------------------------
// Local bundle adjustment.
// ---------------------------------------------------------------------------
namespace gsvloc {
namespace {

bool IsUnitQuaternion(const Eigen::Quaterniond& q) {
  return q.coeffs().allFinite() && std::abs(q.norm() - 1.0) <= 1e-6;
}

// Phone observation: pinhole reprojection error, whitened by the pixel sigma.
struct PhonePixelCost {
  PhonePixelCost(const Camera& camera, const Eigen::Vector2d& pixel, double sigma_px)
      : fx(camera.fx), fy(camera.fy), cx(camera.cx), cy(camera.cy), pixel(pixel), inv_sigma(1.0 / sigma_px) {}

  template <typename T>
  bool operator()(const T* cam_from_enu, const T* center, const T* point, T* residual) const {
    const Eigen::Map<const Eigen::Quaternion<T>> q(cam_from_enu);
    const Eigen::Matrix<T, 3, 1> d(point[0] - center[0], point[1] - center[1], point[2] - center[2]);
    const Eigen::Matrix<T, 3, 1> p = q * d;
    if (!(p.z() > T(1e-6))) return false;
    residual[0] = (T(fx) * p.x() / p.z() + T(cx) - T(pixel.x())) * T(inv_sigma);
    residual[1] = (T(fy) * p.y() / p.z() + T(cy) - T(pixel.y())) * T(inv_sigma);
    return true;
  }

  const double fx, fy, cx, cy;
  const Eigen::Vector2d pixel;
  const double inv_sigma;
};

// Panorama observation: angular error on the sphere of a panorama whose pose
// is its metadata corrected by delta = [delta_rot, delta_center].
struct PanoBearingCost {
  PanoBearingCost(const PanoPose& meta, const Eigen::Vector3d& bearing, double sigma_rad)
      : pano_from_enu(meta.enu_from_pano.conjugate().toRotationMatrix()),
        center(meta.center_enu),
        bearing(bearing),
        tangent(TangentBasis(bearing)),
        inv_sigma(1.0 / sigma_rad) {}

  template <typename T>
  bool operator()(const T* delta, const T* point, T* residual) const {
    const T v[3] = {point[0] - (T(center.x()) + delta[3]), point[1] - (T(center.y()) + delta[4]),
                    point[2] - (T(center.z()) + delta[5])};
    const T minus_rot[3] = {-delta[0], -delta[1], -delta[2]};
    T w[3];
    ceres::AngleAxisRotatePoint(minus_rot, v, w);
    const Eigen::Matrix<T, 3, 1> direction = pano_from_enu.cast<T>() * Eigen::Matrix<T, 3, 1>(w[0], w[1], w[2]);
    AngularResidual<T>(direction, bearing, tangent, residual);
    residual[0] *= T(inv_sigma);
    residual[1] *= T(inv_sigma);
    return true;
  }

  const Eigen::Matrix3d pano_from_enu;
  const Eigen::Vector3d center;
  const Eigen::Vector3d bearing;
  const Eigen::Matrix<double, 3, 2> tangent;
  const double inv_sigma;
};

// Gaussian prior of a panorama on its metadata: delta / sigma, coordinate-wise
// (a weight of 0 disables a coordinate).
struct PanoPriorCost {
  explicit PanoPriorCost(const Eigen::Matrix<double, 6, 1>& weights) : weights(weights) {}
  template <typename T>
  bool operator()(const T* delta, T* residual) const {
    for (int i = 0; i < 6; ++i) residual[i] = delta[i] * T(weights[i]);
    return true;
  }
  const Eigen::Matrix<double, 6, 1> weights;
};

// A weak isotropic prior holding a point near its estimate: added only for the
// covariance, so that a point the data leaves free along its rays (nearly
// parallel rays) regularises the information matrix instead of making it
// singular. Its own variance stays that large; the centre's is then honest.
struct WeakPointPriorCost {
  WeakPointPriorCost(const Eigen::Vector3d& point, double sigma_m) : point(point), inv_sigma(1.0 / sigma_m) {}
  template <typename T>
  bool operator()(const T* p, T* residual) const {
    for (int i = 0; i < 3; ++i) residual[i] = (p[i] - T(point[i])) * T(inv_sigma);
    return true;
  }
  const Eigen::Vector3d point;
  const double inv_sigma;
};

// Gaussian prior on the phone's horizontal centre.
struct PhonePriorCost {
  PhonePriorCost(const Eigen::Vector3d& prior, double sigma_m) : prior(prior), inv_sigma(1.0 / sigma_m) {}
  template <typename T>
  bool operator()(const T* center, T* residual) const {
    residual[0] = (center[0] - T(prior.x())) * T(inv_sigma);
    residual[1] = (center[1] - T(prior.y())) * T(inv_sigma);
    return true;
  }
  const Eigen::Vector3d prior;
  const double inv_sigma;
};

ceres::LinearSolverType CeresSolver(BundleLinearSolver solver) {
  switch (solver) {
    case BundleLinearSolver::kDenseSchur: return ceres::DENSE_SCHUR;
    case BundleLinearSolver::kSparseSchur: return ceres::SPARSE_SCHUR;
    case BundleLinearSolver::kIterativeSchur: return ceres::ITERATIVE_SCHUR;
    case BundleLinearSolver::kDenseQr: return ceres::DENSE_QR;
    case BundleLinearSolver::kSparseNormalCholesky: return ceres::SPARSE_NORMAL_CHOLESKY;
  }
  return ceres::DENSE_SCHUR;
}

// A rotation whose z axis is `axis` (unit): the frame a pair's panorama
// bearings are projected in for the essential matrix.
Eigen::Matrix3d FrameAlong(const Eigen::Vector3d& axis) {
  const Eigen::Matrix<double, 3, 2> t = TangentBasis(axis);
  Eigen::Matrix3d r;  // columns: x, y, z of the pair frame in the panorama frame
  r.col(0) = t.col(0);
  r.col(1) = axis.cross(t.col(0));
  r.col(2) = axis;
  return r;
}

// Essential matrix from >= 8 correspondences x2^T E x1 = 0 (normalised
// homogeneous coordinates), projected onto the essential manifold.
bool EightPoint(const std::vector<Eigen::Vector3d>& x1, const std::vector<Eigen::Vector3d>& x2,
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

double SampsonSq(const Eigen::Matrix3d& e, const Eigen::Vector3d& x1, const Eigen::Vector3d& x2) {
  const Eigen::Vector3d ex1 = e * x1;
  const Eigen::Vector3d etx2 = e.transpose() * x2;
  const double c = x2.dot(ex1);
  const double d = ex1.x() * ex1.x() + ex1.y() * ex1.y() + etx2.x() * etx2.x() + etx2.y() * etx2.y();
  return d > 0.0 ? c * c / d : std::numeric_limits<double>::infinity();
}

// RANSAC over 8-point samples; the best model is refitted on its inliers.
bool RansacEssential(const std::vector<Eigen::Vector3d>& x1, const std::vector<Eigen::Vector3d>& x2,
                     double threshold_sq, int iterations, std::mt19937* rng, Eigen::Matrix3d* best_e,
                     std::vector<int>* best_inliers) {
  const int n = static_cast<int>(x1.size());
  best_inliers->clear();
  std::vector<int> sample(8), inliers;
  std::uniform_int_distribution<int> pick(0, n - 1);
  int needed = iterations;
  for (int it = 0; it < needed && it < iterations; ++it) {
    for (int k = 0; k < 8; ++k) {
      int j;
      do {
        j = pick(*rng);
      } while (std::find(sample.begin(), sample.begin() + k, j) != sample.begin() + k);
      sample[k] = j;
    }
    Eigen::Matrix3d e;
    if (!EightPoint(x1, x2, sample, &e)) continue;
    inliers.clear();
    for (int i = 0; i < n; ++i) {
      if (SampsonSq(e, x1[i], x2[i]) <= threshold_sq) inliers.push_back(i);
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
    if (!EightPoint(x1, x2, *best_inliers, &e)) break;
    inliers.clear();
    for (int i = 0; i < n; ++i) {
      if (SampsonSq(e, x1[i], x2[i]) <= threshold_sq) inliers.push_back(i);
    }
    if (inliers.size() < best_inliers->size()) break;
    *best_inliers = inliers;
    *best_e = e;
  }
  return true;
}

// A (frame, panorama) pair's relative pose and points at unit baseline.
struct PairEstimate {
  bool ok = false;
  int inliers = 0;
  Eigen::Matrix3d enu_from_cam = Eigen::Matrix3d::Identity();
  Eigen::Vector3d direction = Eigen::Vector3d::Zero();  // Unit ENU direction from the panorama to the phone.
  std::vector<std::pair<int, Eigen::Vector3d>> points;  // (track, ENU offset from the panorama at unit baseline)
  std::vector<int> inlier_tracks;  // Tracks consistent with the essential matrix (cheirality included).
};

PairEstimate EstimatePair(const BundleInput& input, int pano, const BundleOptions& options, std::mt19937* rng) {
  PairEstimate out;
  std::vector<int> tracks;
  std::vector<Eigen::Vector3d> bearings;
  for (size_t t = 0; t < input.tracks.size(); ++t) {
    const BundleTrack& track = input.tracks[t];
    for (size_t k = 0; k < track.panoramas.size(); ++k) {
      if (track.panoramas[k] == pano) {
        tracks.push_back(static_cast<int>(t));
        bearings.push_back(track.bearings[k]);
      }
    }
  }
  if (static_cast<int>(tracks.size()) < options.min_pair_matches) return out;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& b : bearings) mean += b;
  if (mean.norm() < 1e-9) return out;
  const Eigen::Matrix3d pano_from_pair = FrameAlong(mean.normalized());
  const Camera& cam = input.camera;
  std::vector<Eigen::Vector3d> x1, x2;
  std::vector<int> which;
  for (size_t i = 0; i < tracks.size(); ++i) {
    const Eigen::Vector3d b = pano_from_pair.transpose() * bearings[i];
    if (b.z() < 0.1) continue;  // More than ~84 deg off the pair's axis.
    const Eigen::Vector2d& px = input.tracks[tracks[i]].pixel;
    x1.emplace_back(b.x() / b.z(), b.y() / b.z(), 1.0);
    x2.emplace_back((px.x() - cam.cx) / cam.fx, (px.y() - cam.cy) / cam.fy, 1.0);
    which.push_back(tracks[i]);
  }
  if (static_cast<int>(x1.size()) < options.min_pair_matches) return out;
  const double threshold = options.essential_threshold_px / cam.fx;
  Eigen::Matrix3d e;
  std::vector<int> inliers;
  const bool rok = RansacEssential(x1, x2, threshold * threshold, options.essential_iterations, rng, &e, &inliers);
  if (!rok) return out;
  if (static_cast<int>(inliers.size()) < options.min_pair_matches) return out;

  const int n = static_cast<int>(x1.size());
  cv::Mat p1(n, 2, CV_64F), p2(n, 2, CV_64F), mask = cv::Mat::zeros(n, 1, CV_8U);
  for (int i = 0; i < n; ++i) {
    p1.at<double>(i, 0) = x1[i].x();
    p1.at<double>(i, 1) = x1[i].y();
    p2.at<double>(i, 0) = x2[i].x();
    p2.at<double>(i, 1) = x2[i].y();
  }
  for (const int i : inliers) mask.at<uchar>(i) = 1;
  cv::Mat e_cv, r_cv, t_cv, points4;
  cv::eigen2cv(e, e_cv);
  int good = 0;
  try {
    good = cv::recoverPose(e_cv, p1, p2, cv::Mat::eye(3, 3, CV_64F), r_cv, t_cv, 100.0, mask, points4);
  } catch (const cv::Exception&) {
    return out;
  }
  if (good < options.min_pair_matches) return out;
  Eigen::Matrix3d cam_from_pair;
  Eigen::Vector3d t;
  cv::cv2eigen(r_cv, cam_from_pair);
  cv::cv2eigen(t_cv, t);
  const PanoPose& meta = input.panoramas[pano];
  const Eigen::Matrix3d enu_from_pair = meta.enu_from_pano.toRotationMatrix() * pano_from_pair;
  out.direction = enu_from_pair * (-cam_from_pair.transpose() * t).normalized();
  out.enu_from_cam = enu_from_pair * cam_from_pair.transpose();
  for (int i = 0; i < n; ++i) {
    if (mask.at<uchar>(i) == 0) continue;
    const double w = points4.at<double>(3, i);
    if (std::abs(w) < 1e-12) continue;
    const Eigen::Vector3d x(points4.at<double>(0, i) / w, points4.at<double>(1, i) / w,
                            points4.at<double>(2, i) / w);
    out.inlier_tracks.push_back(which[i]);
    const Eigen::Vector3d offset = enu_from_pair * x;
    if (offset.allFinite() && offset.norm() > 1e-9) out.points.emplace_back(which[i], offset);
  }
  out.inliers = good;
  out.ok = !out.points.empty() && out.enu_from_cam.allFinite() && out.direction.allFinite();
  return out;
}

// The midpoint of rays from several centres; false unless two of them are
// 1+ deg apart and the point lies in front of every centre.
bool PointFromRays(const std::vector<Eigen::Vector3d>& centers, const std::vector<Eigen::Vector3d>& rays,
                   Eigen::Vector3d* point) {
  const size_t n = rays.size();
  if (n < 2) return false;
  double max_cos = 1.0;
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = i + 1; j < n; ++j) max_cos = std::min(max_cos, rays[i].dot(rays[j]));
  }
  if (max_cos > std::cos(1.0 * kDegToRad)) return false;
  *point = LeastSquaresMidpoint(centers, rays);
  if (!point->allFinite()) return false;
  for (size_t k = 0; k < n; ++k) {
    if ((*point - centers[k]).dot(rays[k]) <= 0.0) return false;
  }
  return true;
}

// Tracks seen by two or more panoramas, triangulated with the panoramas held
// at their metadata (angular-error optimal, up to max_iterations Ceres
// iterations); a point whose rays disagree by more than max_rms_rad (RMS) is
// left out.
void TriangulateTracks(const BundleInput& input, double max_rms_rad, int max_iterations,
                       std::vector<Eigen::Vector3d>* points, std::vector<bool>* ok) {
  const size_t num_tracks = input.tracks.size();
  points->assign(num_tracks, Eigen::Vector3d::Zero());
  ok->assign(num_tracks, false);
  TriangulationOptions tri_options;
  tri_options.max_iterations = max_iterations;
  std::vector<PanoPose> poses;
  for (size_t t = 0; t < num_tracks; ++t) {
    const BundleTrack& track = input.tracks[t];
    if (track.panoramas.size() < 2) continue;
    poses.clear();
    for (const int p : track.panoramas) poses.push_back(input.panoramas[p]);
    const Triangulation tri = TriangulateFromPanoramas(poses, track.bearings, tri_options);
    if (tri.status == TriangulationStatus::kOk && tri.rms_angle_rad <= max_rms_rad) {
      (*points)[t] = tri.point_enu;
      (*ok)[t] = true;
    }
  }
}

// PnP (RANSAC at Tukey's c, then refinement) on the tracks selected by `use`.
// `inliers`, when not null, receives the track indices of the PnP inliers.
PnpResult PoseFromPoints(const BundleInput& input, const std::vector<Eigen::Vector3d>& points,
                         const std::vector<bool>& use, const BundleOptions& options, std::vector<int>* inliers) {
  std::vector<Eigen::Vector3d> pnp_points;
  std::vector<Eigen::Vector2d> pnp_pixels;
  std::vector<int> tracks;
  for (size_t t = 0; t < points.size(); ++t) {
    if (!use[t]) continue;
    pnp_points.push_back(points[t]);
    pnp_pixels.push_back(input.tracks[t].pixel);
    tracks.push_back(static_cast<int>(t));
  }
  PnpOptions pnp_options;
  pnp_options.ransac_threshold_px = options.tukey_c * options.pixel_sigma_px;
  pnp_options.min_inliers = std::max(options.min_inliers, 4);
  PnpResult pnp = EstimateCameraPose(pnp_points, pnp_pixels, input.camera, pnp_options);
  if (inliers != nullptr) {
    inliers->clear();
    for (const int i : pnp.inliers) inliers->push_back(tracks[i]);
  }
  return pnp;
}

// RMS angular disagreement allowed between a track's panorama rays: Tukey's
// c in bearing sigmas, plus the panoramas' own rotation uncertainty unless
// they are held fixed.
double MaxTriangulationRms(const BundleOptions& options) {
  if (options.fix_panoramas) return options.tukey_c * options.bearing_sigma_rad;
  const double pano_rotation_deg =
      options.pano_heading_sigma_deg > 0.0 ? 2.0 * options.pano_heading_sigma_deg : options.rotation_bound_deg;
  return options.tukey_c * options.bearing_sigma_rad + pano_rotation_deg * kDegToRad;
}

void CheckBundleOptions(const BundleOptions& options, const char* fn) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument(std::string(fn) + ": " + error);
}

}  // namespace

const char* ToString(BundleLinearSolver solver) {
  switch (solver) {
    case BundleLinearSolver::kDenseSchur: return "dense_schur";
    case BundleLinearSolver::kSparseSchur: return "sparse_schur";
    case BundleLinearSolver::kIterativeSchur: return "iterative_schur";
    case BundleLinearSolver::kDenseQr: return "dense_qr";
    case BundleLinearSolver::kSparseNormalCholesky: return "sparse_normal_cholesky";
  }
  return "unknown";
}

BundleLinearSolver BundleLinearSolverFromString(const std::string& name) {
  for (const auto s : {BundleLinearSolver::kDenseSchur, BundleLinearSolver::kSparseSchur,
                       BundleLinearSolver::kIterativeSchur, BundleLinearSolver::kDenseQr,
                       BundleLinearSolver::kSparseNormalCholesky}) {
    if (name == ToString(s)) return s;
  }
  throw std::invalid_argument("linear_solver must be one of dense_schur, sparse_schur, iterative_schur, dense_qr, "
                              "sparse_normal_cholesky (got '" + name + "')");
}

const char* ToString(BundleStatus status) {
  switch (status) {
    case BundleStatus::kOk: return "ok";
    case BundleStatus::kTooFewTracks: return "too_few_tracks";
    case BundleStatus::kInitializationFailed: return "initialization_failed";
    case BundleStatus::kSolverFailed: return "solver_failed";
    case BundleStatus::kTooFewInliers: return "too_few_inliers";
    case BundleStatus::kDegenerate: return "degenerate";
  }
  return "unknown";
}

bool BundleOptions::Check(std::string* error) const {
  const auto fail = [error](const char* message) {
    if (error != nullptr) *error = message;
    return false;
  };
  const auto non_negative = [](double v) { return std::isfinite(v) && v >= 0.0; };
  const auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!non_negative(position_bound_m)) return fail("position_bound_m must be finite and >= 0");
  if (!non_negative(rotation_bound_deg) || rotation_bound_deg > 90.0) {
    return fail("rotation_bound_deg must be in [0, 90]");
  }
  if (!non_negative(pano_position_sigma_m)) return fail("pano_position_sigma_m must be finite and >= 0");
  if (!non_negative(pano_heading_sigma_deg)) return fail("pano_heading_sigma_deg must be finite and >= 0");
  if (!positive(pano_tilt_sigma_deg)) return fail("pano_tilt_sigma_deg must be finite and > 0");
  if (!positive(pixel_sigma_px)) return fail("pixel_sigma_px must be finite and > 0");
  if (!positive(bearing_sigma_rad)) return fail("bearing_sigma_rad must be finite and > 0");
  if (!positive(tukey_c)) return fail("tukey_c must be finite and > 0");
  if (!std::isfinite(initial_scale) || initial_scale < 1.0) return fail("initial_scale must be finite and >= 1");
  if (num_stages < 1 || num_stages > 10) return fail("num_stages must be in [1, 10]");
  if (max_iterations < 1) return fail("max_iterations must be >= 1");
  if (num_threads < 1 || num_threads > 256) return fail("num_threads must be in [1, 256]");
  if (min_inliers < 3) return fail("min_inliers must be >= 3");
  if (!non_negative(min_depth_m)) return fail("min_depth_m must be finite and >= 0");
  if (!(min_spread_ratio >= 0.0 && min_spread_ratio < 1.0)) return fail("min_spread_ratio must be in [0, 1)");
  if (!positive(max_position_sigma_m)) return fail("max_position_sigma_m must be finite and > 0");
  if (!positive(essential_threshold_px)) return fail("essential_threshold_px must be finite and > 0");
  if (essential_iterations < 1) return fail("essential_iterations must be >= 1");
  if (min_pair_matches < 8) return fail("min_pair_matches must be >= 8 (the 8-point algorithm)");
  return true;
}

void BundleInput::Check(const char* fn) const {
  std::string error;
  if (!camera.Check(&error)) throw std::invalid_argument(std::string(fn) + ": invalid camera: " + error);
  const auto fail = [fn](const std::string& message) { throw std::invalid_argument(std::string(fn) + ": " + message); };
  for (size_t i = 0; i < panoramas.size(); ++i) {
    if (!panoramas[i].center_enu.allFinite() || !IsUnitQuaternion(panoramas[i].enu_from_pano)) {
      fail("panoramas[" + std::to_string(i) + "] must be finite with a unit quaternion");
    }
  }
  for (size_t t = 0; t < tracks.size(); ++t) {
    const BundleTrack& track = tracks[t];
    const std::string where = "tracks[" + std::to_string(t) + "]";
    if (!track.pixel.allFinite()) fail(where + ".pixel is not finite");
    if (track.panoramas.size() != track.bearings.size()) fail(where + " needs one bearing per panorama");
    for (size_t k = 0; k < track.panoramas.size(); ++k) {
      const int p = track.panoramas[k];
      if (p < 0 || p >= static_cast<int>(panoramas.size())) fail(where + " names a panorama out of range");
      for (size_t j = 0; j < k; ++j) {
        if (track.panoramas[j] == p) fail(where + " names a panorama twice");
      }
      if (!track.bearings[k].allFinite() || std::abs(track.bearings[k].norm() - 1.0) > 1e-6) {
        fail(where + " has a bearing that is not a finite unit vector");
      }
    }
  }
  if (!prior_center_enu.allFinite()) fail("prior_center_enu is not finite");
  if (!std::isfinite(prior_position_sigma_m) || prior_position_sigma_m < 0.0) {
    fail("prior_position_sigma_m must be finite and >= 0");
  }
}

BundleInit InitializeLocalBundle(const BundleInput& input, const BundleOptions& options) {
  const char* fn = "initialize_local_bundle";
  CheckBundleOptions(options, fn);
  input.Check(fn);
  BundleInit init;
  const int num_panos = static_cast<int>(input.panoramas.size());
  const int num_tracks = static_cast<int>(input.tracks.size());
  init.points_enu.assign(num_tracks, Eigen::Vector3d::Zero());
  init.valid.assign(num_tracks, false);
  init.pair_inliers.assign(num_panos, 0);
  if (num_tracks < options.min_inliers || num_panos == 0) return init;

  std::vector<int> count(num_panos, 0);
  for (const auto& track : input.tracks) {
    for (const int p : track.panoramas) ++count[p];
  }
  const int reference = static_cast<int>(std::max_element(count.begin(), count.end()) - count.begin());
  std::mt19937 rng(options.seed);
  std::vector<PairEstimate> pairs(num_panos);
  int best = -1;
  for (int p = 0; p < num_panos; ++p) {
    pairs[p] = EstimatePair(input, p, options, &rng);
    if (!pairs[p].ok) continue;
    init.pair_inliers[p] = pairs[p].inliers;
    if (best < 0 || pairs[p].inliers > pairs[best].inliers) best = p;
  }
  init.reference_panorama = reference;

  // Each pair's metric scale: the median ratio of its points' distances to
  // the same points triangulated from two or more panoramas' metadata
  // (angular-error optimal, as in the fixed-pose strategy), or,
  // with fewer than 5 of those, the baseline that puts the phone nearest the
  // prior along the recovered direction.
  std::vector<Eigen::Vector3d> metric;
  std::vector<bool> has_metric;
  // A start only: a few iterations are enough.
  TriangulateTracks(input, MaxTriangulationRms(options), 10, &metric, &has_metric);
  std::vector<double> scales(num_panos, 0.0);
  for (int p = 0; p < num_panos; ++p) {
    if (!pairs[p].ok) continue;
    const Eigen::Vector3d& center = input.panoramas[p].center_enu;
    std::vector<double> ratios;
    for (const auto& [track, offset] : pairs[p].points) {
      if (has_metric[track]) ratios.push_back((metric[track] - center).norm() / offset.norm());
    }
    if (ratios.size() >= 5) {
      std::nth_element(ratios.begin(), ratios.begin() + ratios.size() / 2, ratios.end());
      scales[p] = ratios[ratios.size() / 2];
    } else {
      const Eigen::Vector3d to_prior = input.prior_center_enu - center;
      scales[p] = std::max({pairs[p].direction.dot(to_prior), 0.25 * to_prior.norm(), 0.5});
    }
  }
  int num_metric = 0;
  for (int t = 0; t < num_tracks; ++t) num_metric += has_metric[t];
  // Without any essential matrix the points triangulated from the panoramas
  // alone still give PnP something to work on.
  if (best < 0 && num_metric < options.min_inliers) {
    init.status = BundleStatus::kInitializationFailed;
    return init;
  }
  const int source = best < 0 ? -1 : (pairs[reference].ok ? reference : best);
  if (source >= 0) {
    init.enu_from_cam = pairs[source].enu_from_cam;
    init.center_enu = input.panoramas[source].center_enu + scales[source] * pairs[source].direction;
  }

  // Every estimate of a point, as its distance from the reference panorama;
  // keep the estimate with the median norm.
  const Eigen::Vector3d ref_center = input.panoramas[reference].center_enu;
  std::vector<std::vector<std::pair<double, Eigen::Vector3d>>> candidates(num_tracks);
  for (int p = 0; p < num_panos; ++p) {
    for (const auto& [track, offset] : pairs[p].points) {
      const Eigen::Vector3d point = input.panoramas[p].center_enu + scales[p] * offset;
      candidates[track].emplace_back((point - ref_center).norm(), point);
    }
  }
  int num_valid = 0;
  for (int t = 0; t < num_tracks; ++t) {
    auto& c = candidates[t];
    if (c.empty() && !has_metric[t]) continue;
    std::sort(c.begin(), c.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    // A point triangulated from two or more panoramas is metric already and
    // independent of any pair's relative pose: it is preferred.
    init.points_enu[t] = has_metric[t] ? metric[t] : c[(c.size() - 1) / 2].second;
    init.valid[t] = true;
    ++num_valid;
  }
  if (num_valid < options.min_inliers) {
    init.status = BundleStatus::kTooFewTracks;
    return init;
  }
  // A panorama observation is used when its pair's essential matrix agrees
  // (observations of pairs that had too few tracks for one are kept).
  init.observation_used.resize(num_tracks);
  std::vector<std::vector<char>> pair_inlier(num_panos, std::vector<char>(num_tracks, 0));
  for (int p = 0; p < num_panos; ++p) {
    for (const int t : pairs[p].inlier_tracks) pair_inlier[p][t] = 1;
  }
  for (int t = 0; t < num_tracks; ++t) {
    const BundleTrack& track = input.tracks[t];
    init.observation_used[t].resize(track.panoramas.size());
    for (size_t k = 0; k < track.panoramas.size(); ++k) {
      const int p = track.panoramas[k];
      init.observation_used[t][k] = !pairs[p].ok || pair_inlier[p][t];
    }
  }

  // Each pair's phone pose carries its own essential-matrix error, so points
  // of different pairs disagree with any one of them. PnP on the selected
  // points gives the phone pose the majority agrees with; every track is then
  // re-triangulated from its panorama rays and the phone's ray.
  // The metric points come first; the pair-scaled ones only when those fail.
  PnpResult pnp = PoseFromPoints(input, init.points_enu, has_metric, options, nullptr);
  if (pnp.status != PnpStatus::kOk) pnp = PoseFromPoints(input, init.points_enu, init.valid, options, nullptr);
  if (pnp.status != PnpStatus::kOk && source < 0) {
    init.status = BundleStatus::kInitializationFailed;
    return init;
  }
  if (pnp.status == PnpStatus::kOk) {
    init.enu_from_cam = pnp.enu_from_cam;
    init.center_enu = pnp.center_enu;
    const Camera& cam = input.camera;
    std::vector<Eigen::Vector3d> centers, rays;
    for (int t = 0; t < num_tracks; ++t) {
      const BundleTrack& track = input.tracks[t];
      centers.assign(1, init.center_enu);
      rays.assign(1, (init.enu_from_cam * Eigen::Vector3d((track.pixel.x() - cam.cx) / cam.fx,
                                                          (track.pixel.y() - cam.cy) / cam.fy, 1.0)).normalized());
      for (size_t k = 0; k < track.panoramas.size(); ++k) {
        if (!init.observation_used[t][k]) continue;
        const PanoPose& pose = input.panoramas[track.panoramas[k]];
        centers.push_back(pose.center_enu);
        rays.push_back(pose.enu_from_pano * track.bearings[k]);
      }
      Eigen::Vector3d point;
      if (PointFromRays(centers, rays, &point)) {
        init.points_enu[t] = point;
        init.valid[t] = true;
      }
    }
  }
  init.status = BundleStatus::kOk;
  return init;
}

BundleInit InitializeFromPanoramas(const BundleInput& input, const BundleOptions& options) {
  const char* fn = "initialize_from_panoramas";
  CheckBundleOptions(options, fn);
  input.Check(fn);
  BundleInit init;
  const int num_tracks = static_cast<int>(input.tracks.size());
  init.pair_inliers.assign(input.panoramas.size(), 0);
  std::vector<bool> triangulated;
  TriangulateTracks(input, MaxTriangulationRms(options), TriangulationOptions().max_iterations, &init.points_enu,
                    &triangulated);
  init.valid.assign(num_tracks, false);
  if (std::count(triangulated.begin(), triangulated.end(), true) < options.min_inliers) {
    init.status = BundleStatus::kTooFewTracks;
    return init;
  }
  std::vector<int> inliers;
  const PnpResult pnp = PoseFromPoints(input, init.points_enu, triangulated, options, &inliers);
  if (pnp.status != PnpStatus::kOk) {
    init.status = BundleStatus::kInitializationFailed;
    return init;
  }
  for (const int t : inliers) init.valid[t] = true;
  init.enu_from_cam = pnp.enu_from_cam;
  init.center_enu = pnp.center_enu;
  init.status = BundleStatus::kOk;
  return init;
}

BundleResult SolveLocalBundle(const BundleInput& input, const Eigen::Matrix3d& enu_from_cam,
                              const Eigen::Vector3d& center_enu, const std::vector<Eigen::Vector3d>& points_enu,
                              const std::vector<bool>& valid, const BundleOptions& options,
                              const std::vector<std::vector<bool>>& observation_used) {
  const char* fn = "solve_local_bundle";
  if (!observation_used.empty()) {
    bool ok = observation_used.size() == input.tracks.size();
    for (size_t t = 0; ok && t < input.tracks.size(); ++t) {
      ok = observation_used[t].size() == input.tracks[t].panoramas.size();
    }
    if (!ok) throw std::invalid_argument(std::string(fn) + ": observation_used must match the tracks' panoramas");
  }
  const auto obs_used = [&](int t, size_t k) { return observation_used.empty() || observation_used[t][k]; };
  CheckBundleOptions(options, fn);
  input.Check(fn);
  const int num_panos = static_cast<int>(input.panoramas.size());
  const int num_tracks = static_cast<int>(input.tracks.size());
  if (static_cast<int>(points_enu.size()) != num_tracks || static_cast<int>(valid.size()) != num_tracks) {
    throw std::invalid_argument(std::string(fn) + ": points_enu and valid need one entry per track");
  }
  if (!enu_from_cam.allFinite() || !(enu_from_cam.transpose() * enu_from_cam).isIdentity(1e-6) ||
      enu_from_cam.determinant() < 0.0) {
    throw std::invalid_argument(std::string(fn) + ": enu_from_cam must be a rotation matrix");
  }
  if (!center_enu.allFinite()) throw std::invalid_argument(std::string(fn) + ": center_enu is not finite");

  BundleResult result;
  result.panoramas = input.panoramas;
  result.pano_deltas.assign(num_panos, Eigen::Matrix<double, 6, 1>::Zero());
  result.points_enu = points_enu;
  result.used.assign(num_tracks, false);
  result.inlier.assign(num_tracks, false);
  result.pano_inliers.assign(num_panos, 0);
  result.enu_from_cam = enu_from_cam;
  result.center_enu = center_enu;

  // Work about the panoramas' centroid so the numbers stay small.
  Eigen::Vector3d origin = center_enu;
  if (num_panos > 0) {
    origin.setZero();
    for (const auto& p : input.panoramas) origin += p.center_enu;
    origin /= num_panos;
  }
  std::vector<PanoPose> local_panos = input.panoramas;
  for (auto& p : local_panos) p.center_enu -= origin;
  Eigen::Quaterniond cam_from_enu(enu_from_cam.transpose());
  cam_from_enu.normalize();
  // All parameters live in one buffer in a fixed layout [q, centre, deltas,
  // points]: Ceres orders covariance blocks by address, so separate heap
  // blocks would make the covariance depend on the allocator.
  std::vector<double> parameters(7 + 6 * num_panos + 3 * num_tracks, 0.0);
  double* q = parameters.data();
  q[0] = cam_from_enu.x();
  q[1] = cam_from_enu.y();
  q[2] = cam_from_enu.z();
  q[3] = cam_from_enu.w();
  Eigen::Map<Eigen::Vector3d> center(parameters.data() + 4);
  center = center_enu - origin;
  std::vector<Eigen::Map<Eigen::Matrix<double, 6, 1>>> deltas;
  std::vector<Eigen::Map<Eigen::Vector3d>> points;
  deltas.reserve(num_panos);
  points.reserve(num_tracks);
  for (int p = 0; p < num_panos; ++p) deltas.emplace_back(parameters.data() + 7 + 6 * p);
  for (int t = 0; t < num_tracks; ++t) points.emplace_back(parameters.data() + 7 + 6 * num_panos + 3 * t);
  int num_used = 0;
  for (int t = 0; t < num_tracks; ++t) {
    bool any_obs = false;
    for (size_t k = 0; k < input.tracks[t].panoramas.size(); ++k) any_obs = any_obs || obs_used(t, k);
    if (!valid[t] || !points_enu[t].allFinite() || !any_obs) continue;
    points[t] = points_enu[t] - origin;
    const double depth = (cam_from_enu * (points[t] - center)).z();
    if (!(depth >= std::max(options.min_depth_m, 1e-3))) continue;
    result.used[t] = true;
    ++num_used;
  }
  if (num_used < options.min_inliers) {
    result.status = BundleStatus::kTooFewTracks;
    return result;
  }

  ceres::Problem::Options problem_options;
  problem_options.enable_fast_removal = true;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  ceres::LossFunctionWrapper loss(new ceres::TukeyLoss(options.tukey_c), ceres::TAKE_OWNERSHIP);
  std::vector<bool> observed(num_panos, false);
  std::vector<PhonePixelCost> phone_costs;
  std::vector<std::vector<PanoBearingCost>> pano_costs(num_tracks);
  phone_costs.reserve(num_tracks);
  for (int t = 0; t < num_tracks; ++t) {
    phone_costs.emplace_back(input.camera, input.tracks[t].pixel, options.pixel_sigma_px);
    if (!result.used[t]) continue;
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PhonePixelCost, 2, 4, 3, 3>(
                                 new PhonePixelCost(phone_costs.back())),
                             &loss, q, center.data(), points[t].data());
    const BundleTrack& track = input.tracks[t];
    for (size_t k = 0; k < track.panoramas.size(); ++k) {
      const int p = track.panoramas[k];
      pano_costs[t].emplace_back(local_panos[p], track.bearings[k], options.bearing_sigma_rad);
      if (!obs_used(t, k)) continue;
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PanoBearingCost, 2, 6, 3>(
                                   new PanoBearingCost(pano_costs[t].back())),
                               &loss, deltas[p].data(), points[t].data());
      observed[p] = true;
    }
  }
  problem.SetManifold(q, new ceres::EigenQuaternionManifold);
  const bool pano_prior = options.pano_position_sigma_m > 0.0 || options.pano_heading_sigma_deg > 0.0;
  Eigen::Matrix<double, 6, 1> prior_weights = Eigen::Matrix<double, 6, 1>::Zero();
  if (pano_prior) {
    const double tilt = 1.0 / (options.pano_tilt_sigma_deg * kDegToRad);
    prior_weights[0] = prior_weights[1] = tilt;
    if (options.pano_heading_sigma_deg > 0.0) prior_weights[2] = 1.0 / (options.pano_heading_sigma_deg * kDegToRad);
    if (options.pano_position_sigma_m > 0.0) {
      prior_weights.tail<3>().setConstant(1.0 / options.pano_position_sigma_m);
    }
  }
  for (int p = 0; p < num_panos; ++p) {
    if (!observed[p]) continue;
    double* d = deltas[p].data();
    if (options.fix_panoramas) {
      problem.SetParameterBlockConstant(d);
      continue;
    }
    if (pano_prior) {
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PanoPriorCost, 6, 6>(new PanoPriorCost(prior_weights)),
                               nullptr, d);
    }
    const double rot = options.rotation_bound_deg * kDegToRad;
    for (int i = 0; i < 6; ++i) {
      const double bound = i < 3 ? rot : options.position_bound_m;
      problem.SetParameterLowerBound(d, i, -bound);
      problem.SetParameterUpperBound(d, i, bound);
    }
  }
  if (input.prior_position_sigma_m > 0.0) {
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PhonePriorCost, 2, 3>(
                                 new PhonePriorCost(input.prior_center_enu - origin, input.prior_position_sigma_m)),
                             nullptr, center.data());
  }
  if (options.fix_points) {
    for (int t = 0; t < num_tracks; ++t) {
      if (result.used[t]) problem.SetParameterBlockConstant(points[t].data());
    }
  }

  ceres::Solver::Options solver;
  solver.linear_solver_type = options.fix_points ? ceres::DENSE_QR : CeresSolver(options.linear_solver);
  if (!options.fix_points) {
    auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
    for (int t = 0; t < num_tracks; ++t) {
      if (result.used[t]) ordering->AddElementToGroup(points[t].data(), 0);
    }
    ordering->AddElementToGroup(q, 1);
    ordering->AddElementToGroup(center.data(), 1);
    for (int p = 0; p < num_panos; ++p) {
      if (observed[p]) ordering->AddElementToGroup(deltas[p].data(), 1);
    }
    solver.linear_solver_ordering = ordering;
  }
  solver.max_num_iterations = options.max_iterations;
  solver.num_threads = options.num_threads;
  solver.function_tolerance = 1e-10;
  solver.parameter_tolerance = 1e-10;
  solver.logging_type = ceres::SILENT;
  for (int stage = 0; stage < options.num_stages; ++stage) {
    const double frac = options.num_stages == 1 ? 0.0 : 1.0 - static_cast<double>(stage) / (options.num_stages - 1);
    loss.Reset(new ceres::TukeyLoss(options.tukey_c * std::pow(options.initial_scale, frac)), ceres::TAKE_OWNERSHIP);
    ceres::Solver::Summary summary;
    ceres::Solve(solver, &problem, &summary);
    result.iterations += summary.num_successful_steps + summary.num_unsuccessful_steps;
    result.initial_cost = summary.initial_cost;
    result.final_cost = summary.final_cost;
    if (!summary.IsSolutionUsable()) {
      result.status = BundleStatus::kSolverFailed;
      return result;
    }
  }
  // Ceres projects its LM steps onto the bounds, which can stall short of
  // the constrained minimum once a bound is active. Holding the coordinates
  // that sit on a bound (SubsetManifold) and solving again finishes the job
  // on that face; repeated while the active set grows.
  if (!options.fix_panoramas) {
    std::vector<std::vector<int>> active(num_panos);
    for (int polish = 0; polish < 3; ++polish) {
      bool grew = false;
      for (int p = 0; p < num_panos; ++p) {
        if (!observed[p]) continue;
        const double rot = options.rotation_bound_deg * kDegToRad;
        std::vector<int> now;
        for (int i = 0; i < 6; ++i) {
          const double bound = i < 3 ? rot : options.position_bound_m;
          if (std::abs(deltas[p][i]) >= bound * (1.0 - 1e-9)) now.push_back(i);
        }
        if (now.size() > active[p].size()) {
          active[p] = now;
          grew = true;
          if (now.size() == 6) {
            problem.SetParameterBlockConstant(deltas[p].data());
          } else {
            problem.SetManifold(deltas[p].data(), new ceres::SubsetManifold(6, now));
          }
        }
      }
      if (!grew) break;
      ceres::Solver::Summary summary;
      ceres::Solve(solver, &problem, &summary);
      result.iterations += summary.num_successful_steps + summary.num_unsuccessful_steps;
      if (!summary.IsSolutionUsable()) {
        result.status = BundleStatus::kSolverFailed;
        return result;
      }
      result.final_cost = summary.final_cost;
    }
  }
  Eigen::Quaterniond solved(q[3], q[0], q[1], q[2]);
  solved.normalize();
  if (!solved.coeffs().allFinite() || !center.allFinite()) {
    result.status = BundleStatus::kSolverFailed;
    return result;
  }

  // Inliers: whitened residual norms within c, at the solution.
  const double c = options.tukey_c;
  double sum_sq_px = 0.0;
  for (int t = 0; t < num_tracks; ++t) {
    if (!result.used[t]) continue;
    double r[2] = {0.0, 0.0};
    const bool in_front = phone_costs[t](q, center.data(), points[t].data(), r);
    const bool phone_ok = in_front && std::hypot(r[0], r[1]) <= c;
    int pano_ok = 0;
    std::vector<bool> pano_in(pano_costs[t].size(), false);
    for (size_t k = 0; k < pano_costs[t].size(); ++k) {
      if (!obs_used(t, k)) continue;
      double s[2];
      pano_costs[t][k](deltas[input.tracks[t].panoramas[k]].data(), points[t].data(), s);
      pano_in[k] = std::hypot(s[0], s[1]) <= c;
      pano_ok += pano_in[k];
    }
    if (phone_ok && pano_ok > 0) {
      result.inlier[t] = true;
      ++result.num_inliers;
      sum_sq_px += (r[0] * r[0] + r[1] * r[1]) * options.pixel_sigma_px * options.pixel_sigma_px;
      for (size_t k = 0; k < pano_in.size(); ++k) result.pano_inliers[input.tracks[t].panoramas[k]] += pano_in[k];
    }
  }
  result.enu_from_cam = solved.conjugate().toRotationMatrix();
  result.center_enu = center + origin;
  for (int p = 0; p < num_panos; ++p) {
    result.pano_deltas[p] = deltas[p];
    const Eigen::Vector3d rot = deltas[p].head<3>();
    const double angle = rot.norm();
    const Eigen::Quaterniond dq =
        angle > 0.0 ? Eigen::Quaterniond(Eigen::AngleAxisd(angle, rot / angle)) : Eigen::Quaterniond::Identity();
    result.panoramas[p].enu_from_pano = (dq * input.panoramas[p].enu_from_pano).normalized();
    result.panoramas[p].center_enu = input.panoramas[p].center_enu + deltas[p].tail<3>();
  }
  for (int t = 0; t < num_tracks; ++t) {
    if (result.used[t]) result.points_enu[t] = points[t] + origin;
  }
  if (result.num_inliers > 0) result.rms_reprojection_px = std::sqrt(sum_sq_px / result.num_inliers);
  if (result.num_inliers < options.min_inliers) {
    result.status = BundleStatus::kTooFewInliers;
    return result;
  }
  // Inliers that all lie on one image line or one 3D line pin no pose down.
  // The 3D spread leaves out points over 5x the median distance from the
  // phone: a few far, low-parallax points would dominate it.
  {
    std::vector<double> distances;
    for (int t = 0; t < num_tracks; ++t) {
      if (result.inlier[t]) distances.push_back((result.points_enu[t] - result.center_enu).norm());
    }
    std::nth_element(distances.begin(), distances.begin() + distances.size() / 2, distances.end());
    const double max_distance = 5.0 * distances[distances.size() / 2];
    Eigen::Vector2d mean_px = Eigen::Vector2d::Zero();
    Eigen::Vector3d mean_pt = Eigen::Vector3d::Zero();
    int num_near = 0;
    for (int t = 0; t < num_tracks; ++t) {
      if (!result.inlier[t]) continue;
      mean_px += input.tracks[t].pixel;
      if ((result.points_enu[t] - result.center_enu).norm() > max_distance) continue;
      mean_pt += result.points_enu[t];
      ++num_near;
    }
    mean_px /= result.num_inliers;
    mean_pt /= std::max(num_near, 1);
    Eigen::Matrix2d cov_px = Eigen::Matrix2d::Zero();
    Eigen::Matrix3d cov_pt = Eigen::Matrix3d::Zero();
    for (int t = 0; t < num_tracks; ++t) {
      if (!result.inlier[t]) continue;
      const Eigen::Vector2d d = input.tracks[t].pixel - mean_px;
      cov_px += d * d.transpose();
      if ((result.points_enu[t] - result.center_enu).norm() > max_distance) continue;
      const Eigen::Vector3d e = result.points_enu[t] - mean_pt;
      cov_pt += e * e.transpose();
    }
    const Eigen::Vector2d ev_px = Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(cov_px / result.num_inliers).eigenvalues();
    const Eigen::Vector3d ev_pt = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(cov_pt / std::max(num_near, 1)).eigenvalues();
    const double spread = options.min_spread_ratio * options.min_spread_ratio;
    if (!(ev_px[1] >= 4.0) || !(ev_px[0] >= spread * ev_px[1]) || !(ev_pt[1] >= spread * ev_pt[2])) {
      result.status = BundleStatus::kDegenerate;
      return result;
    }
  }
  result.status = BundleStatus::kOk;

  if (options.compute_covariance) {
    // Points without two inlier rays carry no information: drop them so the
    // Jacobian has full rank. Without a pano prior the panoramas' gauge is
    // set only by the bounds, so the covariance is conditional on them.
    for (int t = 0; t < num_tracks; ++t) {
      if (result.used[t] && !result.inlier[t]) problem.RemoveParameterBlock(points[t].data());
    }
    if (!pano_prior) {
      for (int p = 0; p < num_panos; ++p) {
        if (observed[p]) problem.SetParameterBlockConstant(deltas[p].data());
      }
    }
    const std::vector<std::pair<const double*, const double*>> blocks = {{center.data(), center.data()}};
    Eigen::Matrix<double, 3, 3, Eigen::RowMajor> cov;
    auto compute = [&]() {
      ceres::Covariance::Options cov_options;
      cov_options.algorithm_type = ceres::SPARSE_QR;
      cov_options.num_threads = options.num_threads;
      ceres::Covariance covariance(cov_options);
      return covariance.Compute(blocks, &problem) &&
             covariance.GetCovarianceBlock(center.data(), center.data(), cov.data()) && cov.allFinite();
    };
    bool have = compute();
    if (!have) {
      // Rank deficient (a point whose inlier rays are nearly parallel): a
      // weak prior on every point (1 km) makes the information matrix
      // invertible without telling the centre anything it does not know. A
      // pseudo-inverse would instead drop those directions and understate
      // the centre's variance.
      constexpr double kWeakPointSigmaM = 1000.0;
      for (int t = 0; t < num_tracks; ++t) {
        if (!result.used[t] || !result.inlier[t]) continue;
        problem.AddResidualBlock(new ceres::AutoDiffCostFunction<WeakPointPriorCost, 3, 3>(
                                     new WeakPointPriorCost(points[t], kWeakPointSigmaM)),
                                 nullptr, points[t].data());
      }
      have = compute();
    }
    if (have) {
      result.center_covariance = cov;
      result.covariance_ok = true;
      const double largest = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(cov).eigenvalues()[2];
      if (!(std::sqrt(std::max(largest, 0.0)) <= options.max_position_sigma_m)) result.status = BundleStatus::kDegenerate;
    }
  }
  return result;
}

}  // namespace gsvloc
