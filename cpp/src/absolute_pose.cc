#include "gsvloc/absolute_pose.h"

#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <random>
#include <sstream>
#include <stdexcept>

#include <Eigen/Dense>
#include <Eigen/Eigenvalues>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>

namespace gsvloc {

const char* ToString(PnpStatus status) {
  switch (status) {
    case PnpStatus::kOk: return "ok";
    case PnpStatus::kTooFewPoints: return "too_few_points";
    case PnpStatus::kDegenerateGeometry: return "degenerate_geometry";
    case PnpStatus::kTooFewInliers: return "too_few_inliers";
  }
  return "unknown";
}

const char* ToString(PnpMinimalSolver solver) {
  switch (solver) {
    case PnpMinimalSolver::kP3p: return "p3p";
    case PnpMinimalSolver::kEpnp: return "epnp";
  }
  return "unknown";
}

PnpMinimalSolver PnpMinimalSolverFromString(const std::string& name) {
  for (const auto s : {PnpMinimalSolver::kP3p, PnpMinimalSolver::kEpnp}) {
    if (name == ToString(s)) return s;
  }
  throw std::invalid_argument("minimal_solver must be 'p3p' or 'epnp' (got '" + name + "')");
}

namespace {

// cam_from_object: x_cam = rotation * x + translation.
struct PoseModel {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
};

// The correspondences (object points about their centroid) and the pinhole.
struct PnpScene {
  const std::vector<cv::Point3d>& object;
  const std::vector<cv::Point2d>& image;
  double fx, fy, cx, cy;
};

constexpr double kMinDepth = 1e-9;

// The MSAC cost of a model (each residual's squared pixel error, truncated at
// the threshold's square; a point behind the camera costs the threshold's),
// and its inliers when asked. Stops early, returning infinity, once the cost
// passes `stop_above`.
double MsacCost(const PnpScene& scene, const PoseModel& model, double threshold_sq, double stop_above,
                std::vector<int>* inliers) {
  if (inliers != nullptr) inliers->clear();
  double cost = 0.0;
  const int n = static_cast<int>(scene.object.size());
  for (int i = 0; i < n; ++i) {
    const cv::Point3d& p = scene.object[i];
    const Eigen::Vector3d x = model.rotation * Eigen::Vector3d(p.x, p.y, p.z) + model.translation;
    double e2 = threshold_sq;
    if (x.z() > kMinDepth) {
      const double du = scene.fx * x.x() / x.z() + scene.cx - scene.image[i].x;
      const double dv = scene.fy * x.y() / x.z() + scene.cy - scene.image[i].y;
      e2 = du * du + dv * dv;
      if (e2 < threshold_sq) {
        if (inliers != nullptr) inliers->push_back(i);
      } else {
        e2 = threshold_sq;
      }
    }
    cost += e2;
    if (cost > stop_above) return std::numeric_limits<double>::infinity();
  }
  return cost;
}

// Gauss-Newton on the reprojection error of `points`, the rotation
// perturbed on the left (rotation <- Exp(dtheta) rotation). False when the
// normal equations are singular or the pose leaves the points' front.
bool RefitGaussNewton(const PnpScene& scene, const std::vector<int>& points, int iterations, PoseModel* model) {
  PoseModel m = *model;
  for (int it = 0; it < iterations; ++it) {
    Eigen::Matrix<double, 6, 6> normal = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 1> rhs = Eigen::Matrix<double, 6, 1>::Zero();
    for (const int i : points) {
      const cv::Point3d& p = scene.object[i];
      const Eigen::Vector3d r = m.rotation * Eigen::Vector3d(p.x, p.y, p.z);
      const Eigen::Vector3d x = r + m.translation;
      if (x.z() <= kMinDepth) return false;
      const double iz = 1.0 / x.z();
      Eigen::Matrix<double, 2, 3> d_proj;
      d_proj << scene.fx * iz, 0.0, -scene.fx * x.x() * iz * iz, 0.0, scene.fy * iz, -scene.fy * x.y() * iz * iz;
      Eigen::Matrix<double, 3, 6> d_x;
      d_x << 0.0, r.z(), -r.y(), 1.0, 0.0, 0.0,  // d(x)/d(dtheta) = -[r]x, d(x)/d(dt) = I
          -r.z(), 0.0, r.x(), 0.0, 1.0, 0.0,
          r.y(), -r.x(), 0.0, 0.0, 0.0, 1.0;
      const Eigen::Matrix<double, 2, 6> j = d_proj * d_x;
      const Eigen::Vector2d e(scene.fx * x.x() * iz + scene.cx - scene.image[i].x,
                              scene.fy * x.y() * iz + scene.cy - scene.image[i].y);
      normal += j.transpose() * j;
      rhs -= j.transpose() * e;
    }
    const Eigen::LDLT<Eigen::Matrix<double, 6, 6>> ldlt(normal);
    if (ldlt.info() != Eigen::Success) return false;
    const Eigen::Matrix<double, 6, 1> step = ldlt.solve(rhs);
    if (!step.allFinite()) return false;
    const Eigen::Vector3d w = step.head<3>();
    const double angle = w.norm();
    const Eigen::Matrix3d turn =
        angle > 0.0 ? Eigen::AngleAxisd(angle, w / angle).toRotationMatrix() : Eigen::Matrix3d::Identity();
    m.rotation = turn * m.rotation;
    m.translation = turn * m.translation + step.tail<3>();  // x = Exp(w) (R p + t) + dt, to first order
    if (step.norm() < 1e-12) break;
  }
  *model = m;
  return true;
}

// The real roots of a4 x^4 + a3 x^3 + a2 x^2 + a1 x + a0 (a4 != 0): the
// companion matrix's real eigenvalues, each polished by two Newton steps.
int QuarticRealRoots(const double a[5], double roots[4]) {
  Eigen::Matrix4d companion = Eigen::Matrix4d::Zero();
  companion.block<3, 3>(1, 0).setIdentity();
  for (int i = 0; i < 4; ++i) companion(i, 3) = -a[i] / a[4];
  const Eigen::EigenSolver<Eigen::Matrix4d> solver(companion, false);
  if (solver.info() != Eigen::Success) return 0;
  int n = 0;
  const double scale = companion.cwiseAbs().maxCoeff() + 1.0;
  for (int i = 0; i < 4; ++i) {
    const std::complex<double> z = solver.eigenvalues()[i];
    if (std::abs(z.imag()) > 1e-6 * scale) continue;
    double x = z.real();
    for (int it = 0; it < 2; ++it) {
      const double f = (((a[4] * x + a[3]) * x + a[2]) * x + a[1]) * x + a[0];
      const double df = ((4.0 * a[4] * x + 3.0 * a[3]) * x + 2.0 * a[2]) * x + a[1];
      if (df == 0.0) break;
      x -= f / df;
    }
    roots[n++] = x;
  }
  return n;
}

// The rigid motion taking three world points onto three camera points
// (least squares, Kabsch): camera = rotation * world + translation.
bool AlignThree(const Eigen::Vector3d world[3], const Eigen::Vector3d camera[3], PoseModel* model) {
  const Eigen::Vector3d mw = (world[0] + world[1] + world[2]) / 3.0;
  const Eigen::Vector3d mc = (camera[0] + camera[1] + camera[2]) / 3.0;
  Eigen::Matrix3d cross = Eigen::Matrix3d::Zero();
  for (int i = 0; i < 3; ++i) cross += (camera[i] - mc) * (world[i] - mw).transpose();
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(cross, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0.0) d(2, 2) = -1.0;
  model->rotation = svd.matrixU() * d * svd.matrixV().transpose();
  model->translation = mc - model->rotation * mw;
  return model->rotation.allFinite() && model->translation.allFinite();
}

// Up to four poses of three correspondences: Grunert's solution (as reviewed
// by Haralick et al., IJCV 1994). With s_i the depths along the unit rays
// f_i, s_2 = u s_1 and s_3 = v s_1, the law of cosines on the triangle's
// sides gives a quartic in v; each real root gives u, then s_1, and the
// camera points s_i f_i are aligned with the world points.
void SolveP3P(const PnpScene& scene, const int sample[3], std::vector<PoseModel>* models) {
  models->clear();
  Eigen::Vector3d f[3], world[3];
  for (int j = 0; j < 3; ++j) {
    const int i = sample[j];
    f[j] = Eigen::Vector3d((scene.image[i].x - scene.cx) / scene.fx, (scene.image[i].y - scene.cy) / scene.fy, 1.0)
               .normalized();
    world[j] = Eigen::Vector3d(scene.object[i].x, scene.object[i].y, scene.object[i].z);
  }
  const double a2 = (world[1] - world[2]).squaredNorm();  // the sides opposite each point
  const double b2 = (world[0] - world[2]).squaredNorm();
  const double c2 = (world[0] - world[1]).squaredNorm();
  if (!(b2 > 0.0)) return;
  const double ca = f[1].dot(f[2]), cb = f[0].dot(f[2]), cg = f[0].dot(f[1]);
  const double p = (a2 - c2) / b2, q = (a2 + c2) / b2;
  const double ra = a2 / b2, rc = c2 / b2, rb = (b2 - c2) / b2, rba = (b2 - a2) / b2;
  double coeffs[5];
  coeffs[4] = (p - 1.0) * (p - 1.0) - 4.0 * rc * ca * ca;
  coeffs[3] = 4.0 * (p * (1.0 - p) * cb - (1.0 - q) * ca * cg + 2.0 * rc * ca * ca * cb);
  coeffs[2] = 2.0 * (p * p - 1.0 + 2.0 * p * p * cb * cb + 2.0 * rb * ca * ca - 4.0 * q * ca * cb * cg +
                     2.0 * rba * cg * cg);
  coeffs[1] = 4.0 * (-p * (1.0 + p) * cb + 2.0 * ra * cg * cg * cb - (1.0 - q) * ca * cg);
  coeffs[0] = (1.0 + p) * (1.0 + p) - 4.0 * ra * cg * cg;
  if (!(std::abs(coeffs[4]) > 1e-12 * (std::abs(coeffs[0]) + std::abs(coeffs[2]) + 1e-300))) return;
  double roots[4];
  const int num_roots = QuarticRealRoots(coeffs, roots);
  for (int r = 0; r < num_roots; ++r) {
    const double v = roots[r];
    if (!(v > 0.0)) continue;
    const double den = 2.0 * (cg - v * ca);
    if (std::abs(den) < 1e-12) continue;
    const double u = ((p - 1.0) * v * v - 2.0 * p * cb * v + 1.0 + p) / den;
    if (!(u > 0.0)) continue;
    const double s1_sq = b2 / (1.0 + v * v - 2.0 * v * cb);
    if (!(s1_sq > 0.0)) continue;
    const double s1 = std::sqrt(s1_sq);
    const Eigen::Vector3d camera[3] = {s1 * f[0], u * s1 * f[1], v * s1 * f[2]};
    PoseModel m;
    if (AlignThree(world, camera, &m)) models->push_back(m);
  }
}

// Three distinct correspondences, the points not on a line.
bool DrawSample(const PnpScene& scene, std::mt19937* rng, int sample[3]) {
  const int n = static_cast<int>(scene.object.size());
  std::uniform_int_distribution<int> pick(0, n - 1);
  sample[0] = pick(*rng);
  do sample[1] = pick(*rng); while (sample[1] == sample[0]);
  do sample[2] = pick(*rng); while (sample[2] == sample[0] || sample[2] == sample[1]);
  const cv::Point3d a = scene.object[sample[1]] - scene.object[sample[0]];
  const cv::Point3d b = scene.object[sample[2]] - scene.object[sample[0]];
  const double scale = std::max(a.dot(a), b.dot(b));
  return scale > 0.0 && a.cross(b).dot(a.cross(b)) > 1e-12 * scale * scale;
}

// The iterations the adaptive rule asks for with an inlier share w: the
// confidence that one sample of three was all inliers.
double RequiredIterations(double inlier_share, double confidence) {
  const double all_in = inlier_share * inlier_share * inlier_share;
  if (all_in >= 1.0) return 1.0;
  if (all_in <= 0.0) return std::numeric_limits<double>::infinity();
  return std::log(1.0 - confidence) / std::log(1.0 - all_in);
}

// LO-MSAC with P3P samples: a new best model is refit on its inliers by
// Gauss-Newton while that lowers the cost; stops when the adaptive rule is
// met. False when no model had three inliers.
bool P3PRansac(const PnpScene& scene, const PnpOptions& options, PoseModel* best_model) {
  const int n = static_cast<int>(scene.object.size());
  const double threshold_sq = options.ransac_threshold_px * options.ransac_threshold_px;
  std::mt19937 rng(options.seed);
  std::vector<PoseModel> models;
  std::vector<int> inliers;
  double best_cost = std::numeric_limits<double>::infinity();
  int best_inliers = 0;
  double required = options.max_iterations;
  for (int iteration = 0; iteration < options.max_iterations && iteration < required; ++iteration) {
    int sample[3];
    if (!DrawSample(scene, &rng, sample)) continue;
    SolveP3P(scene, sample, &models);
    for (PoseModel& model : models) {
      const double cost = MsacCost(scene, model, threshold_sq, best_cost, &inliers);
      if (!(cost < best_cost)) continue;
      best_cost = cost;
      *best_model = model;
      best_inliers = static_cast<int>(inliers.size());
      for (int lo = 0; lo < options.local_iterations && static_cast<int>(inliers.size()) >= 6; ++lo) {
        PoseModel refit = *best_model;
        if (!RefitGaussNewton(scene, inliers, 5, &refit)) break;
        std::vector<int> refit_inliers;
        const double refit_cost = MsacCost(scene, refit, threshold_sq, best_cost, &refit_inliers);
        if (!(refit_cost < best_cost)) break;
        best_cost = refit_cost;
        *best_model = refit;
        best_inliers = static_cast<int>(refit_inliers.size());
        inliers.swap(refit_inliers);
      }
      required = std::min<double>(options.max_iterations,
                                  RequiredIterations(static_cast<double>(best_inliers) / n, options.confidence));
    }
  }
  return best_inliers >= 3;
}

// Whether the points lie (nearly) on a line: the second principal spread
// under 1e-3 of the first.
bool OnALine(const std::vector<cv::Point3d>& points, const std::vector<int>& which) {
  if (which.size() < 3) return true;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const int i : which) mean += Eigen::Vector3d(points[i].x, points[i].y, points[i].z);
  mean /= static_cast<double>(which.size());
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const int i : which) {
    const Eigen::Vector3d d = Eigen::Vector3d(points[i].x, points[i].y, points[i].z) - mean;
    scatter += d * d.transpose();
  }
  const Eigen::Vector3d ev = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(scatter).eigenvalues();
  return !(ev[1] > 1e-6 * ev[2]);
}

}  // namespace

bool PnpOptions::Check(std::string* error) const {
  const auto fail = [error](const char* message) {
    if (error != nullptr) *error = message;
    return false;
  };
  if (!std::isfinite(ransac_threshold_px) || ransac_threshold_px <= 0.0) {
    return fail("ransac_threshold_px must be finite and > 0");
  }
  if (!(confidence > 0.0 && confidence < 1.0)) return fail("confidence must be in (0, 1)");
  // OpenCV's RANSAC cannot be interrupted: 1e5 samples bound it to seconds.
  if (max_iterations < 1 || max_iterations > 100000) return fail("max_iterations must be in [1, 100000]");
  if (min_inliers < 4) return fail("min_inliers must be >= 4");
  if (local_iterations < 0 || local_iterations > 100) return fail("local_iterations must be in [0, 100]");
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
  if (options.minimal_solver == PnpMinimalSolver::kP3p) {
    const PnpScene scene{object, image, camera.fx, camera.fy, camera.cx, camera.cy};
    PoseModel model;
    if (!P3PRansac(scene, options, &model)) {
      result.status = PnpStatus::kDegenerateGeometry;
      return result;
    }
    const double threshold_sq = options.ransac_threshold_px * options.ransac_threshold_px;
    MsacCost(scene, model, threshold_sq, std::numeric_limits<double>::infinity(), &inliers);
    if (static_cast<int>(inliers.size()) >= 4) {
      // Levenberg-Marquardt on the inliers, then the inliers of the refined pose.
      cv::Mat rotation(3, 3, CV_64F);
      for (int a = 0; a < 3; ++a) {
        for (int b = 0; b < 3; ++b) rotation.at<double>(a, b) = model.rotation(a, b);
      }
      cv::Rodrigues(rotation, rvec);
      tvec = (cv::Mat_<double>(3, 1) << model.translation.x(), model.translation.y(), model.translation.z());
      std::vector<cv::Point3d> object_in;
      std::vector<cv::Point2d> image_in;
      for (const int i : inliers) {
        object_in.push_back(object[i]);
        image_in.push_back(image[i]);
      }
      cv::solvePnPRefineLM(object_in, image_in, k, cv::noArray(), rvec, tvec);
      cv::Mat refined;
      cv::Rodrigues(rvec, refined);
      for (int a = 0; a < 3; ++a) {
        for (int b = 0; b < 3; ++b) model.rotation(a, b) = refined.at<double>(a, b);
        model.translation[a] = tvec.at<double>(a);
      }
      if (model.rotation.allFinite() && model.translation.allFinite()) {
        MsacCost(scene, model, threshold_sq, std::numeric_limits<double>::infinity(), &inliers);
      }
    }
    if (OnALine(object, inliers)) {
      result.status = PnpStatus::kDegenerateGeometry;
      return result;
    }
  } else {
    bool found = false;
    try {
      found = cv::solvePnPRansac(object, image, k, cv::noArray(), rvec, tvec, false, options.max_iterations,
                                 static_cast<float>(options.ransac_threshold_px), options.confidence, inliers,
                                 cv::SOLVEPNP_EPNP);
    } catch (const cv::Exception&) {
      found = false;  // OpenCV rejects some degenerate sets by throwing
    }
    if (!found || rvec.empty() || tvec.empty()) {
      result.status = PnpStatus::kDegenerateGeometry;
      return result;
    }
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
  if (options.minimal_solver == PnpMinimalSolver::kEpnp) {
    cv::solvePnPRefineLM(object_in, image_in, k, cv::noArray(), rvec, tvec);
  }
  cv::Mat rmat;
  cv::Rodrigues(rvec, rmat);
  Eigen::Matrix3d cam_from_world;
  Eigen::Vector3d t;
  cv::cv2eigen(rmat, cam_from_world);
  cv::cv2eigen(tvec, t);
  if (!cam_from_world.allFinite() || !t.allFinite()) {
    result.status = PnpStatus::kDegenerateGeometry;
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
