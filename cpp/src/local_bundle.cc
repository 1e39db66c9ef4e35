// The local bundle adjustment: the Ceres problem (phone pose, points, bounded
// panoramas with their priors), the graduated Tukey solve, the inlier
// classification, the degeneracy tests and the centre covariance. The
// initialisation is in bundle_init.cc.
#include "gsvloc/local_bundle.h"

#include <ceres/ceres.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <sstream>
#include <stdexcept>

#include <Eigen/Dense>

#include "ceres_interrupt.h"
#include "gsvloc/cost_functions.h"
#include "gsvloc/interrupt.h"
#include "gsvloc/threads.h"
#include "local_bundle_internal.h"

namespace gsvloc {
namespace {

bool IsUnitQuaternion(const Eigen::Quaterniond& q) {
  return q.coeffs().allFinite() && std::abs(q.norm() - 1.0) <= 1e-6;
}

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


// ---- SolveLocalBundle, step by step ------------------------------------------

// Whether panorama observation k of track t enters the problem.
bool ObservationUsed(const std::vector<std::vector<bool>>& observation_used, int t, size_t k) {
  return observation_used.empty() || observation_used[t][k];
}

bool HasPanoPrior(const BundleOptions& options) {
  return options.pano_position_sigma_m > 0.0 || options.pano_heading_sigma_deg > 0.0;
}

// Throws std::invalid_argument naming the first malformed argument.
void CheckSolveArguments(const char* fn, const BundleInput& input, const Eigen::Matrix3d& enu_from_cam,
                         const Eigen::Vector3d& center_enu, const std::vector<Eigen::Vector3d>& points_enu,
                         const std::vector<bool>& valid, const BundleOptions& options,
                         const std::vector<std::vector<bool>>& observation_used) {
  if (!observation_used.empty()) {
    bool ok = observation_used.size() == input.tracks.size();
    for (size_t t = 0; ok && t < input.tracks.size(); ++t) {
      ok = observation_used[t].size() == input.tracks[t].panoramas.size();
    }
    if (!ok) throw std::invalid_argument(std::string(fn) + ": observation_used must match the tracks' panoramas");
  }
  CheckBundleOptions(options, fn);
  input.Check(fn);
  const int num_tracks = static_cast<int>(input.tracks.size());
  if (static_cast<int>(points_enu.size()) != num_tracks || static_cast<int>(valid.size()) != num_tracks) {
    throw std::invalid_argument(std::string(fn) + ": points_enu and valid need one entry per track");
  }
  if (!enu_from_cam.allFinite() || !(enu_from_cam.transpose() * enu_from_cam).isIdentity(1e-6) ||
      enu_from_cam.determinant() < 0.0) {
    throw std::invalid_argument(std::string(fn) + ": enu_from_cam must be a rotation matrix");
  }
  if (!center_enu.allFinite()) throw std::invalid_argument(std::string(fn) + ": center_enu is not finite");
}

ceres::Problem::Options LocalProblemOptions() {
  ceres::Problem::Options problem_options;
  // No fast removal: it keeps each parameter block's residual blocks in an
  // unordered_set of pointers, so removing the outliers' points before the
  // covariance would order the residual blocks (the Jacobian's rows, and so
  // the sparse QR's rounding) by heap address. Without it the removal scans
  // the residual blocks in the order they were added.
  problem_options.enable_fast_removal = false;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  return problem_options;
}

// The Ceres problem of one solve. All parameters live in one buffer in a
// fixed layout [q, centre, deltas, points]: Ceres orders covariance blocks by
// address, so separate heap blocks would make the covariance depend on the
// allocator. q is cam_from_enu (Eigen's x, y, z, w); the centre, the
// panoramas (local_panos) and the points are relative to `origin`. Every
// robust residual shares `loss`, whose Tukey constant the stages reset. The
// costs of every observation of the used tracks are kept for ClassifyInliers.
struct LocalProblem {
  LocalProblem(int num_panos, int num_tracks, double tukey_c)
      : parameters(7 + 6 * num_panos + 3 * num_tracks, 0.0),
        q(parameters.data()),
        center(parameters.data() + 4),
        problem(LocalProblemOptions()),
        loss(new ceres::TukeyLoss(tukey_c), ceres::TAKE_OWNERSHIP),
        observed(num_panos, false),
        pano_costs(num_tracks) {
    deltas.reserve(num_panos);
    points.reserve(num_tracks);
    for (int p = 0; p < num_panos; ++p) deltas.emplace_back(parameters.data() + 7 + 6 * p);
    for (int t = 0; t < num_tracks; ++t) points.emplace_back(parameters.data() + 7 + 6 * num_panos + 3 * t);
    phone_costs.reserve(num_tracks);
  }
  LocalProblem(const LocalProblem&) = delete;
  LocalProblem& operator=(const LocalProblem&) = delete;

  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  std::vector<PanoPose> local_panos;
  std::vector<double> parameters;
  double* q;
  Eigen::Map<Eigen::Vector3d> center;
  std::vector<Eigen::Map<Eigen::Matrix<double, 6, 1>>> deltas;
  std::vector<Eigen::Map<Eigen::Vector3d>> points;
  ceres::Problem problem;
  ceres::LossFunctionWrapper loss;
  std::vector<bool> observed;  // Per panorama: some observation entered the problem.
  std::vector<PhonePixelCost> phone_costs;
  std::vector<std::vector<PanoBearingCost>> pano_costs;
};

// Works about the panoramas' centroid (the phone's centre when there are
// none) so the numbers stay small.
void SetOrigin(const BundleInput& input, const Eigen::Vector3d& center_enu, LocalProblem* lp) {
  const int num_panos = static_cast<int>(input.panoramas.size());
  Eigen::Vector3d origin = center_enu;
  if (num_panos > 0) {
    origin.setZero();
    for (const auto& p : input.panoramas) origin += p.center_enu;
    origin /= num_panos;
  }
  lp->origin = origin;
  lp->local_panos = input.panoramas;
  for (auto& p : lp->local_panos) p.center_enu -= origin;
}

// Sets the initial phone pose and the initial points of the usable tracks
// (valid, finite, with a used panorama observation, and at least
// max(min_depth_m, 1 mm) in front of the phone) and marks those tracks used.
// Returns their number.
int SetInitialValues(const BundleInput& input, const Eigen::Matrix3d& enu_from_cam,
                     const Eigen::Vector3d& center_enu, const std::vector<Eigen::Vector3d>& points_enu,
                     const std::vector<bool>& valid, const BundleOptions& options,
                     const std::vector<std::vector<bool>>& observation_used, LocalProblem* lp,
                     BundleResult* result) {
  const int num_tracks = static_cast<int>(input.tracks.size());
  Eigen::Quaterniond cam_from_enu(enu_from_cam.transpose());
  cam_from_enu.normalize();
  double* q = lp->q;
  q[0] = cam_from_enu.x();
  q[1] = cam_from_enu.y();
  q[2] = cam_from_enu.z();
  q[3] = cam_from_enu.w();
  lp->center = center_enu - lp->origin;
  int num_used = 0;
  for (int t = 0; t < num_tracks; ++t) {
    bool any_obs = false;
    for (size_t k = 0; k < input.tracks[t].panoramas.size(); ++k) {
      any_obs = any_obs || ObservationUsed(observation_used, t, k);
    }
    if (!valid[t] || !points_enu[t].allFinite() || !any_obs) continue;
    lp->points[t] = points_enu[t] - lp->origin;
    const double depth = (cam_from_enu * (lp->points[t] - lp->center)).z();
    if (!(depth >= std::max(options.min_depth_m, 1e-3))) continue;
    result->used[t] = true;
    ++num_used;
  }
  return num_used;
}

// The robust residuals (Tukey's loss): each used track's phone observation
// and its used panorama observations; then the quaternion manifold.
void AddObservations(const BundleInput& input, const BundleOptions& options,
                     const std::vector<std::vector<bool>>& observation_used, const BundleResult& result,
                     LocalProblem* lp) {
  const int num_tracks = static_cast<int>(input.tracks.size());
  for (int t = 0; t < num_tracks; ++t) {
    lp->phone_costs.emplace_back(input.camera, input.tracks[t].pixel, options.pixel_sigma_px);
    if (!result.used[t]) continue;
    lp->problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PhonePixelCost, 2, 4, 3, 3>(
                                     new PhonePixelCost(lp->phone_costs.back())),
                                 &lp->loss, lp->q, lp->center.data(), lp->points[t].data());
    const BundleTrack& track = input.tracks[t];
    for (size_t k = 0; k < track.panoramas.size(); ++k) {
      const int p = track.panoramas[k];
      lp->pano_costs[t].emplace_back(lp->local_panos[p], track.bearings[k], options.bearing_sigma_rad);
      if (!ObservationUsed(observation_used, t, k)) continue;
      lp->problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PanoBearingCost, 2, 6, 3>(
                                       new PanoBearingCost(lp->pano_costs[t].back())),
                                   &lp->loss, lp->deltas[p].data(), lp->points[t].data());
      lp->observed[p] = true;
    }
  }
  lp->problem.SetManifold(lp->q, new ceres::EigenQuaternionManifold);
}

// The observed panoramas: held constant (fix_panoramas), or bounded and,
// with a pano sigma, pulled towards their metadata by a Gaussian prior (a
// Cauchy one on the position with pano_position_cauchy_sigmas). The
// phone's horizontal prior, and the points held when fix_points.
void AddPriorsAndBounds(const BundleInput& input, const BundleOptions& options, const BundleResult& result,
                        LocalProblem* lp) {
  const int num_panos = static_cast<int>(input.panoramas.size());
  const int num_tracks = static_cast<int>(input.tracks.size());
  const bool pano_prior = HasPanoPrior(options);
  const bool robust_position = options.pano_position_sigma_m > 0.0 && options.pano_position_cauchy_sigmas > 0.0;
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
    if (!lp->observed[p]) continue;
    double* d = lp->deltas[p].data();
    if (options.fix_panoramas) {
      lp->problem.SetParameterBlockConstant(d);
      continue;
    }
    if (pano_prior && robust_position) {
      // Two blocks, so that the loss weighs the position's residual only.
      Eigen::Matrix<double, 6, 1> rotation = prior_weights, position = prior_weights;
      rotation.tail<3>().setZero();
      position.head<3>().setZero();
      lp->problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<PanoPriorCost, 6, 6>(new PanoPriorCost(rotation)), nullptr, d);
      lp->problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<PanoPriorCost, 6, 6>(new PanoPriorCost(position)),
          new ceres::CauchyLoss(options.pano_position_cauchy_sigmas), d);
    } else if (pano_prior) {
      lp->problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<PanoPriorCost, 6, 6>(new PanoPriorCost(prior_weights)), nullptr, d);
    }
    const double rot = options.rotation_bound_deg * kDegToRad;
    for (int i = 0; i < 6; ++i) {
      const double bound = i < 3 ? rot : options.position_bound_m;
      lp->problem.SetParameterLowerBound(d, i, -bound);
      lp->problem.SetParameterUpperBound(d, i, bound);
    }
  }
  if (input.prior_position_sigma_m > 0.0) {
    lp->problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PhonePriorCost, 2, 3>(new PhonePriorCost(
                                     input.prior_center_enu - lp->origin, input.prior_position_sigma_m)),
                                 nullptr, lp->center.data());
  }
  if (options.fix_points) {
    for (int t = 0; t < num_tracks; ++t) {
      if (result.used[t]) lp->problem.SetParameterBlockConstant(lp->points[t].data());
    }
  }
}

// Ceres' options: the Schur ordering eliminates the points first (dense QR
// when they are held).
ceres::Solver::Options SolverOptions(const BundleOptions& options, const BundleResult& result,
                                     LocalProblem* lp) {
  const int num_panos = static_cast<int>(lp->deltas.size());
  const int num_tracks = static_cast<int>(lp->points.size());
  ceres::Solver::Options solver;
  solver.linear_solver_type = options.fix_points ? ceres::DENSE_QR : CeresSolver(options.linear_solver);
  if (!options.fix_points) {
    auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
    for (int t = 0; t < num_tracks; ++t) {
      if (result.used[t]) ordering->AddElementToGroup(lp->points[t].data(), 0);
    }
    ordering->AddElementToGroup(lp->q, 1);
    ordering->AddElementToGroup(lp->center.data(), 1);
    for (int p = 0; p < num_panos; ++p) {
      if (lp->observed[p]) ordering->AddElementToGroup(lp->deltas[p].data(), 1);
    }
    solver.linear_solver_ordering = ordering;
  }
  solver.max_num_iterations = options.max_iterations;
  solver.num_threads = ResolveThreads(options.num_threads);
  solver.function_tolerance = 1e-10;
  solver.parameter_tolerance = 1e-10;
  solver.logging_type = ceres::SILENT;
  solver.callbacks.push_back(internal::InterruptCallbackInstance());
  return solver;
}

// Graduated robustness: num_stages solves whose Tukey constant shrinks
// geometrically from tukey_c * initial_scale to tukey_c. False when a stage
// gives no usable solution.
bool SolveRobustStages(const BundleOptions& options, const ceres::Solver::Options& solver, LocalProblem* lp,
                       BundleResult* result) {
  for (int stage = 0; stage < options.num_stages; ++stage) {
    const double frac = options.num_stages == 1 ? 0.0 : 1.0 - static_cast<double>(stage) / (options.num_stages - 1);
    lp->loss.Reset(new ceres::TukeyLoss(options.tukey_c * std::pow(options.initial_scale, frac)),
                   ceres::TAKE_OWNERSHIP);
    ceres::Solver::Summary summary;
    ceres::Solve(solver, &lp->problem, &summary);
    ThrowIfInterrupted("LocalBundle.solve");
    result->iterations += summary.num_successful_steps + summary.num_unsuccessful_steps;
    result->initial_cost = summary.initial_cost;
    result->final_cost = summary.final_cost;
    if (!summary.IsSolutionUsable()) return false;
  }
  return true;
}

// Ceres projects its LM steps onto the bounds, which can stall short of
// the constrained minimum once a bound is active. Holding the coordinates
// that sit on a bound (SubsetManifold) and solving again finishes the job
// on that face; repeated while the active set grows. False when a solve
// gives no usable solution.
bool PolishOnBounds(const BundleOptions& options, const ceres::Solver::Options& solver, LocalProblem* lp,
                    BundleResult* result) {
  const int num_panos = static_cast<int>(lp->deltas.size());
  std::vector<std::vector<int>> active(num_panos);
  for (int polish = 0; polish < 3; ++polish) {
    bool grew = false;
    for (int p = 0; p < num_panos; ++p) {
      if (!lp->observed[p]) continue;
      const double rot = options.rotation_bound_deg * kDegToRad;
      std::vector<int> now;
      for (int i = 0; i < 6; ++i) {
        const double bound = i < 3 ? rot : options.position_bound_m;
        if (std::abs(lp->deltas[p][i]) >= bound * (1.0 - 1e-9)) now.push_back(i);
      }
      if (now.size() > active[p].size()) {
        active[p] = now;
        grew = true;
        if (now.size() == 6) {
          lp->problem.SetParameterBlockConstant(lp->deltas[p].data());
        } else {
          lp->problem.SetManifold(lp->deltas[p].data(), new ceres::SubsetManifold(6, now));
        }
      }
    }
    if (!grew) break;
    ceres::Solver::Summary summary;
    ceres::Solve(solver, &lp->problem, &summary);
    ThrowIfInterrupted("LocalBundle.solve");
    result->iterations += summary.num_successful_steps + summary.num_unsuccessful_steps;
    if (!summary.IsSolutionUsable()) return false;
    result->final_cost = summary.final_cost;
  }
  return true;
}

// Inliers: whitened residual norms within c, at the solution. A used track is
// an inlier when its phone observation and at least one of its used panorama
// observations are; pano_inliers counts the inlier panorama observations of
// the inlier tracks. Also sets the variance factor and the redundancy.
// Returns the inliers' sum of squared phone errors, px^2.
double ClassifyInliers(const BundleInput& input, const BundleOptions& options,
                       const std::vector<std::vector<bool>>& observation_used, const LocalProblem& lp,
                       BundleResult* result) {
  const int num_tracks = static_cast<int>(input.tracks.size());
  const double c = options.tukey_c;
  double sum_sq_px = 0.0, sum_sq_whitened = 0.0;
  int num_observations = 0;
  for (int t = 0; t < num_tracks; ++t) {
    if (!result->used[t]) continue;
    double r[2] = {0.0, 0.0};
    const bool in_front = lp.phone_costs[t](lp.q, lp.center.data(), lp.points[t].data(), r);
    const bool phone_ok = in_front && std::hypot(r[0], r[1]) <= c;
    int pano_ok = 0;
    double pano_sq = 0.0;
    std::vector<bool> pano_in(lp.pano_costs[t].size(), false);
    for (size_t k = 0; k < lp.pano_costs[t].size(); ++k) {
      if (!ObservationUsed(observation_used, t, k)) continue;
      double s[2];
      lp.pano_costs[t][k](lp.deltas[input.tracks[t].panoramas[k]].data(), lp.points[t].data(), s);
      pano_in[k] = std::hypot(s[0], s[1]) <= c;
      pano_ok += pano_in[k];
      if (pano_in[k]) pano_sq += s[0] * s[0] + s[1] * s[1];
    }
    if (phone_ok && pano_ok > 0) {
      result->inlier[t] = true;
      ++result->num_inliers;
      sum_sq_px += (r[0] * r[0] + r[1] * r[1]) * options.pixel_sigma_px * options.pixel_sigma_px;
      sum_sq_whitened += r[0] * r[0] + r[1] * r[1] + pano_sq;
      num_observations += 1 + pano_ok;
      for (size_t k = 0; k < pano_in.size(); ++k) result->pano_inliers[input.tracks[t].panoramas[k]] += pano_in[k];
    }
  }
  int num_unknowns = 6 + (options.fix_points ? 0 : 3 * result->num_inliers);
  if (!options.fix_panoramas) {
    for (const int n : result->pano_inliers) num_unknowns += n > 0 ? 6 : 0;
  }
  result->redundancy = 2 * num_observations - num_unknowns;
  if (result->redundancy > 0) {
    // A 2-D Gaussian residual kept when its norm is within c has the mean
    // square 2 * kappa, kappa = (1 - (1 + c^2 / 2) e^(-c^2 / 2)) / (1 - e^(-c^2 / 2)).
    const double e = std::exp(-0.5 * c * c);
    const double kappa = (1.0 - (1.0 + 0.5 * c * c) * e) / (1.0 - e);
    result->variance_factor = sum_sq_whitened / (kappa * result->redundancy);
  }
  return sum_sq_px;
}

// The adjusted phone pose, panoramas and points, back about the ENU origin,
// and the RMS reprojection error of the inliers.
void WriteSolution(const BundleInput& input, const Eigen::Quaterniond& solved, double sum_sq_px,
                   const LocalProblem& lp, BundleResult* result) {
  const int num_panos = static_cast<int>(input.panoramas.size());
  const int num_tracks = static_cast<int>(input.tracks.size());
  result->enu_from_cam = solved.conjugate().toRotationMatrix();
  result->center_enu = lp.center + lp.origin;
  for (int p = 0; p < num_panos; ++p) {
    result->pano_deltas[p] = lp.deltas[p];
    const Eigen::Vector3d rot = lp.deltas[p].head<3>();
    const double angle = rot.norm();
    const Eigen::Quaterniond dq =
        angle > 0.0 ? Eigen::Quaterniond(Eigen::AngleAxisd(angle, rot / angle)) : Eigen::Quaterniond::Identity();
    result->panoramas[p].enu_from_pano = (dq * input.panoramas[p].enu_from_pano).normalized();
    result->panoramas[p].center_enu = input.panoramas[p].center_enu + lp.deltas[p].tail<3>();
  }
  for (int t = 0; t < num_tracks; ++t) {
    if (result->used[t]) result->points_enu[t] = lp.points[t] + lp.origin;
  }
  if (result->num_inliers > 0) result->rms_reprojection_px = std::sqrt(sum_sq_px / result->num_inliers);
}

// Inliers that all lie on one image line or one 3D line pin no pose down:
// true when the inliers' pixels and points spread in two directions (see
// BundleOptions::min_spread_ratio). The 3D spread leaves out points over 5x
// the median distance from the phone: a few far, low-parallax points would
// dominate it.
bool InliersSpread(const BundleInput& input, const BundleOptions& options, const BundleResult& result) {
  const int num_tracks = static_cast<int>(input.tracks.size());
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
  return ev_px[1] >= 4.0 && ev_px[0] >= spread * ev_px[1] && ev_pt[1] >= spread * ev_pt[2];
}

// The phone centre's covariance (ceres::Covariance, sparse QR) at the
// solution; result->status becomes kDegenerateGeometry when its largest sigma exceeds
// max_position_sigma_m. Points without two inlier rays carry no information:
// they are dropped so the Jacobian has full rank. Without a pano prior the
// panoramas' gauge is set only by the bounds, so the covariance is
// conditional on them. With scale_covariance the image observations weigh
// 1 / covariance_scale as much (the priors as they are).
void ComputeCenterCovariance(const BundleOptions& options, LocalProblem* lp, BundleResult* result) {
  const int num_panos = static_cast<int>(lp->deltas.size());
  const int num_tracks = static_cast<int>(lp->points.size());
  ceres::Problem& problem = lp->problem;
  for (int t = 0; t < num_tracks; ++t) {
    if (result->used[t] && !result->inlier[t]) problem.RemoveParameterBlock(lp->points[t].data());
  }
  if (!HasPanoPrior(options)) {
    for (int p = 0; p < num_panos; ++p) {
      if (lp->observed[p]) problem.SetParameterBlockConstant(lp->deltas[p].data());
    }
  }
  if (options.scale_covariance && std::isfinite(result->variance_factor)) {
    // The image observations' information over the scale: Tukey's rho times
    // 1 / scale (its cut, in whitened units, stays at c).
    const double r = result->redundancy;
    result->covariance_scale = (options.variance_prior_dof + r * result->variance_factor) /
                               (options.variance_prior_dof + r);
    lp->loss.Reset(new ceres::ScaledLoss(new ceres::TukeyLoss(options.tukey_c), 1.0 / result->covariance_scale,
                                         ceres::TAKE_OWNERSHIP),
                   ceres::TAKE_OWNERSHIP);
  }
  const double* center = lp->center.data();
  std::vector<std::pair<const double*, const double*>> blocks = {{center, center}};
  // The panoramas whose centre the phone's depends on through their prior.
  const bool sensitive = !options.fix_panoramas && options.pano_position_sigma_m > 0.0;
  std::vector<int> prior_panos;
  for (int p = 0; sensitive && p < num_panos; ++p) {
    if (!lp->observed[p]) continue;
    prior_panos.push_back(p);
    blocks.emplace_back(center, lp->deltas[p].data());
  }
  Eigen::Matrix<double, 3, 3, Eigen::RowMajor> cov;
  std::vector<Eigen::Matrix<double, 3, 6, Eigen::RowMajor>> cross(prior_panos.size());
  auto compute = [&]() {
    ceres::Covariance::Options cov_options;
    cov_options.algorithm_type = ceres::SPARSE_QR;
    cov_options.num_threads = ResolveThreads(options.num_threads);
    ceres::Covariance covariance(cov_options);
    if (!covariance.Compute(blocks, &problem) || !covariance.GetCovarianceBlock(center, center, cov.data()) ||
        !cov.allFinite()) {
      return false;
    }
    for (size_t k = 0; k < prior_panos.size(); ++k) {
      if (!covariance.GetCovarianceBlock(center, lp->deltas[prior_panos[k]].data(), cross[k].data())) return false;
    }
    return true;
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
      if (!result->used[t] || !result->inlier[t]) continue;
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<WeakPointPriorCost, 3, 3>(
                                   new WeakPointPriorCost(lp->points[t], kWeakPointSigmaM)),
                               nullptr, lp->points[t].data());
    }
    have = compute();
  }
  if (have) {
    result->center_covariance = cov;
    result->covariance_ok = true;
    if (sensitive) {
      // d centre / d metadata = Sigma[centre, delta_centre] * W, W the prior's
      // information on the centre as the Hessian holds it: 1 / sigma^2, times
      // rho'(s) = 1 / (1 + s / a^2) under the Cauchy loss (Ceres' corrector
      // only rescales by sqrt(rho') there, as rho'' < 0).
      const double info = 1.0 / (options.pano_position_sigma_m * options.pano_position_sigma_m);
      result->pano_center_sensitivity.assign(num_panos, Eigen::Matrix3d::Zero());
      for (size_t k = 0; k < prior_panos.size(); ++k) {
        double weight = info;
        if (options.pano_position_cauchy_sigmas > 0.0) {
          const double s = lp->deltas[prior_panos[k]].tail<3>().squaredNorm() * info;
          const double a2 = options.pano_position_cauchy_sigmas * options.pano_position_cauchy_sigmas;
          weight *= 1.0 / (1.0 + s / a2);
        }
        result->pano_center_sensitivity[prior_panos[k]] = cross[k].rightCols<3>() * weight;
      }
    }
    const double largest = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(cov).eigenvalues()[2];
    if (!(std::sqrt(std::max(largest, 0.0)) <= options.max_position_sigma_m)) {
      result->status = BundleStatus::kDegenerateGeometry;
    }
  }
}

}  // namespace

void CheckBundleOptions(const BundleOptions& options, const char* fn) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument(std::string(fn) + ": " + error);
}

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
    case BundleStatus::kDegenerateGeometry: return "degenerate_geometry";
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
  if (!non_negative(pano_position_cauchy_sigmas)) return fail("pano_position_cauchy_sigmas must be finite and >= 0");
  if (!positive(pixel_sigma_px)) return fail("pixel_sigma_px must be finite and > 0");
  if (!positive(bearing_sigma_rad)) return fail("bearing_sigma_rad must be finite and > 0");
  if (!positive(tukey_c)) return fail("tukey_c must be finite and > 0");
  if (!std::isfinite(initial_scale) || initial_scale < 1.0) return fail("initial_scale must be finite and >= 1");
  if (num_stages < 1 || num_stages > 10) return fail("num_stages must be in [1, 10]");
  if (max_iterations < 1 || max_iterations > 1000) return fail("max_iterations must be in [1, 1000]");
  if (num_threads < 0 || num_threads > kMaxThreads) {
    return fail("num_threads must be in [0, 256] (0: OpenMP's default)");
  }
  if (min_inliers < 3) return fail("min_inliers must be >= 3");
  if (!non_negative(min_depth_m)) return fail("min_depth_m must be finite and >= 0");
  if (!(min_spread_ratio >= 0.0 && min_spread_ratio < 1.0)) return fail("min_spread_ratio must be in [0, 1)");
  if (!positive(max_position_sigma_m)) return fail("max_position_sigma_m must be finite and > 0");
  if (!non_negative(variance_prior_dof)) return fail("variance_prior_dof must be finite and >= 0");
  if (!positive(essential_threshold_px)) return fail("essential_threshold_px must be finite and > 0");
  if (essential_iterations < 1 || essential_iterations > 100000) {
    return fail("essential_iterations must be in [1, 100000]");
  }
  if (min_pair_matches < 8) return fail("min_pair_matches must be >= 8 (the 8-point algorithm)");
  if (!(max_start_prior_sigmas >= 0.0) || !std::isfinite(max_start_prior_sigmas)) {
    return fail("max_start_prior_sigmas must be finite and >= 0");
  }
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

BundleResult SolveLocalBundle(const BundleInput& input, const Eigen::Matrix3d& enu_from_cam,
                              const Eigen::Vector3d& center_enu, const std::vector<Eigen::Vector3d>& points_enu,
                              const std::vector<bool>& valid, const BundleOptions& options,
                              const std::vector<std::vector<bool>>& observation_used) {
  CheckSolveArguments("solve_local_bundle", input, enu_from_cam, center_enu, points_enu, valid, options,
                      observation_used);
  const int num_panos = static_cast<int>(input.panoramas.size());
  const int num_tracks = static_cast<int>(input.tracks.size());

  BundleResult result;
  result.panoramas = input.panoramas;
  result.pano_deltas.assign(num_panos, Eigen::Matrix<double, 6, 1>::Zero());
  result.points_enu = points_enu;
  result.used.assign(num_tracks, false);
  result.inlier.assign(num_tracks, false);
  result.pano_inliers.assign(num_panos, 0);
  result.pano_center_sensitivity.assign(num_panos, Eigen::Matrix3d::Constant(std::nan("")));
  result.enu_from_cam = enu_from_cam;
  result.center_enu = center_enu;

  LocalProblem lp(num_panos, num_tracks, options.tukey_c);
  SetOrigin(input, center_enu, &lp);
  const int num_used =
      SetInitialValues(input, enu_from_cam, center_enu, points_enu, valid, options, observation_used, &lp, &result);
  if (num_used < options.min_inliers) {
    result.status = BundleStatus::kTooFewTracks;
    return result;
  }
  AddObservations(input, options, observation_used, result, &lp);
  AddPriorsAndBounds(input, options, result, &lp);
  const ceres::Solver::Options solver = SolverOptions(options, result, &lp);
  if (!SolveRobustStages(options, solver, &lp, &result) ||
      (!options.fix_panoramas && !PolishOnBounds(options, solver, &lp, &result))) {
    result.status = BundleStatus::kSolverFailed;
    return result;
  }
  Eigen::Quaterniond solved(lp.q[3], lp.q[0], lp.q[1], lp.q[2]);
  solved.normalize();
  if (!solved.coeffs().allFinite() || !lp.center.allFinite()) {
    result.status = BundleStatus::kSolverFailed;
    return result;
  }

  const double sum_sq_px = ClassifyInliers(input, options, observation_used, lp, &result);
  WriteSolution(input, solved, sum_sq_px, lp, &result);
  if (result.num_inliers < options.min_inliers) {
    result.status = BundleStatus::kTooFewInliers;
    return result;
  }
  if (!InliersSpread(input, options, result)) {
    result.status = BundleStatus::kDegenerateGeometry;
    return result;
  }
  result.status = BundleStatus::kOk;
  if (options.compute_covariance) ComputeCenterCovariance(options, &lp, &result);
  return result;
}

}  // namespace gsvloc
