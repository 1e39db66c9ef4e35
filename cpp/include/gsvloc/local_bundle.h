// Local bundle adjustment of one phone frame against nearby panoramas, and
// its initialisation.
//
// Convention: ENU world, metres. A panorama's pose is enu_from_pano (its own
// frame: centre column north, row 0 zenith; see EnuFromPano in geometry.h)
// and its centre in ENU. Bearings are unit directions in the panorama's own
// frame, as EnuDirectionFromPanoPixel(uv, W, H, 0) gives them. The phone
// camera uses OpenCV axes.
#ifndef GSVLOC_LOCAL_BUNDLE_H_
#define GSVLOC_LOCAL_BUNDLE_H_

#include <cmath>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "gsvloc/camera.h"
#include "gsvloc/geometry.h"

namespace gsvloc {

// ---------------------------------------------------------------------------
// Local bundle adjustment of one phone frame against nearby panoramas.
//
// Parameters: the phone pose (cam_from_enu quaternion on Ceres'
// EigenQuaternionManifold and the camera centre in ENU), one 6-vector per
// panorama [delta_rot (3), delta_center (3)] that maps its metadata pose to
// enu_from_pano = Exp(delta_rot) * enu_from_pano_meta and
// center = center_meta + delta_center (delta_rot is an ENU rotation vector:
// its up component is minus the heading change), and one ENU point per
// track. The panorama blocks are bounded coordinate-wise by Ceres parameter
// bounds: |delta_rot_i| <= rotation_bound_deg and |delta_center_i| <=
// position_bound_m.
//
// Residuals, each whitened by its sigma so that Tukey's c applies to both
// kinds in the same units:
//   phone: (projected - observed pixel) / pixel_sigma_px (pinhole, 2-vector);
//   panorama: AngularResidual / bearing_sigma_rad (2-vector, radians).
// bearing_sigma_rad is usually pixel_sigma_px / f of the virtual view the
// panorama features were detected in, so that one pixel of error weighs the
// same in the frame and in a view. Both carry Tukey's biweight with
// c = tukey_c (3 by default) on the whitened norm. Gaussian priors pull each
// panorama towards its metadata when the pano sigmas are > 0 (the position
// prior under a Cauchy loss when pano_position_cauchy_sigmas > 0), and the
// phone's horizontal centre towards the prior when prior_position_sigma_m > 0.
// ---------------------------------------------------------------------------

// One feature of the phone frame and the panoramas it was matched in.
struct BundleTrack {
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();  // Phone-frame pixel (OpenCV coordinates).
  std::vector<int> panoramas;                       // Distinct indices into BundleInput::panoramas.
  std::vector<Eigen::Vector3d> bearings;            // Unit directions in each panorama's own frame.
};

struct BundleInput {
  Camera camera;                        // Phone camera.
  std::vector<PanoPose> panoramas;      // Poses from the metadata.
  std::vector<BundleTrack> tracks;
  Eigen::Vector3d prior_center_enu = Eigen::Vector3d::Zero();  // Phone prior (EKF or GPS), ENU metres.
  double prior_position_sigma_m = 0.0;  // > 0: Gaussian prior on the phone's E and N; 0: none.
  // Throws std::invalid_argument naming the first problem.
  void Check(const char* fn) const;
};

enum class BundleLinearSolver { kDenseSchur, kSparseSchur, kIterativeSchur, kDenseQr, kSparseNormalCholesky };
const char* ToString(BundleLinearSolver solver);
// Throws std::invalid_argument for an unknown name.
BundleLinearSolver BundleLinearSolverFromString(const std::string& name);

struct BundleOptions {
  double position_bound_m = 5.0;       // m, bound on each ENU component of a panorama's centre change.
  double rotation_bound_deg = 5.0;     // deg, bound on each component of a panorama's rotation change.
  double pano_position_sigma_m = 0.0;  // m, Gaussian prior on panorama centres; 0 = no prior.
  double pano_heading_sigma_deg = 0.0; // deg, Gaussian prior on panorama headings; 0 = no prior.
  double pano_tilt_sigma_deg = 0.5;    // deg, prior on pitch and roll, used when either prior above is on.
  // > 0: the position prior is robust, a Cauchy loss on its whitened norm with
  // this scale (in sigmas), so a panorama whose metadata is metres off weighs
  // little and goes where its rays put it; 0: Gaussian.
  double pano_position_cauchy_sigmas = 0.0;
  double pixel_sigma_px = 2.0;         // px, phone observation sigma.
  double bearing_sigma_rad = 2.0 / 554.0;  // rad, panorama observation sigma.
  double tukey_c = 3.0;                // Tukey biweight constant, in sigmas.
  // Graduated robustness: num_stages solves whose Tukey constant shrinks
  // geometrically from tukey_c * initial_scale to tukey_c, so that an
  // initial guess a few sigmas off is pulled in before outliers are cut.
  double initial_scale = 8.0;
  int num_stages = 1;
  bool fix_panoramas = false;          // Hold the panoramas at their metadata (fixed-pose BA).
  bool fix_points = false;             // Hold the points at their initial values.
  BundleLinearSolver linear_solver = BundleLinearSolver::kDenseSchur;
  int max_iterations = 50;             // Ceres iterations per stage.
  int num_threads = 1;                 // Ceres threads.
  bool compute_covariance = true;      // Phone centre covariance (ceres::Covariance).
  // Weigh the image observations in the covariance with the variance of
  // unit weight the residuals show (BundleResult::covariance_scale) rather
  // than with pixel_sigma_px and bearing_sigma_rad as given: a covariance
  // that matches the fit's noise (a-posteriori, as in photogrammetry); the
  // priors keep their sigmas.
  bool scale_covariance = false;
  // The a-priori sigmas count as this many degrees of freedom next to the
  // fit's redundancy: covariance_scale = (dof + r * variance_factor) / (dof + r),
  // so a fit with little redundancy stays near the sigmas as given.
  double variance_prior_dof = 20.0;
  int min_inliers = 6;                 // Fewer inlier tracks is a failure.
  double min_depth_m = 0.2;            // m, points closer to (or behind) the phone are dropped.
  // Degeneracy: the inliers' second principal spread (pixels in the frame,
  // points in 3D) must be at least this fraction of the first, the pixels
  // must spread over 2 px, and the centre's largest 1-sigma (when the
  // covariance is computed) must not exceed max_position_sigma_m.
  double min_spread_ratio = 0.05;
  double max_position_sigma_m = 10.0;  // m
  // Initialisation (InitializeLocalBundle).
  double essential_threshold_px = 3.0; // px (phone), Sampson error of an 8-point RANSAC inlier.
  int essential_iterations = 400;      // RANSAC iterations per (frame, panorama) pair.
  int min_pair_matches = 15;           // A pair needs this many tracks (and inliers) for an essential matrix.
  // A start whose centre lies further from the phone prior than this many of
  // its sigmas (horizontally) is not used: the PnP start then falls back to
  // the best pair's, or the initialisation fails. 3.72 is the 99.9 % gate of
  // two degrees of freedom; 0 switches the gate off (and so does a prior
  // sigma of 0).
  double max_start_prior_sigmas = 3.72;
  unsigned int seed = 0;               // RANSAC seed; results are deterministic.
  bool Check(std::string* error) const;
};

enum class BundleStatus {
  kOk,
  kTooFewTracks,          // Fewer than min_inliers usable tracks.
  kInitializationFailed,  // Neither an essential matrix nor PnP on panorama-triangulated points gave a pose.
  kSolverFailed,          // Ceres returned no usable solution.
  kTooFewInliers,         // A solution, but fewer than min_inliers inlier tracks.
  kDegenerateGeometry,            // Inliers on a line, or a centre the data does not pin down.
};
const char* ToString(BundleStatus status);

struct BundleInit {
  BundleStatus status = BundleStatus::kTooFewTracks;
  int reference_panorama = -1;   // The panorama the points were initialised in.
  Eigen::Matrix3d enu_from_cam = Eigen::Matrix3d::Identity();
  Eigen::Vector3d center_enu = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3d> points_enu;  // One per track.
  std::vector<bool> valid;                  // Track got an initial point.
  std::vector<int> pair_inliers;            // Essential-matrix inliers per panorama (0: pair failed).
  // Per track, per panorama observation: whether the pair's essential matrix
  // agrees with it (always true for a pair that had too few tracks).
  std::vector<std::vector<bool>> observation_used;
};

// Initial phone pose and points: for each (frame, panorama) pair with enough
// tracks, an 8-point essential matrix in RANSAC (normalised coordinates),
// OpenCV's recoverPose and its triangulation. A pair's unit baseline is
// scaled so that the phone lands nearest to the prior along the recovered
// direction. Every estimate of a point is expressed in the frame of the
// reference panorama (the one with the most tracks) and the estimate with
// the median L2 norm is kept. The phone pose comes from the reference pair
// (or the pair with the most inliers when that one fails), then from PnP
// (RANSAC) on the selected points when that succeeds; every track is then
// re-triangulated from the phone's ray and its essential-consistent
// panorama rays.
BundleInit InitializeLocalBundle(const BundleInput& input, const BundleOptions& options);

// The fixed-pose strategy's start: every track seen by two or more
// panoramas triangulated with the panoramas at their metadata (rays that
// disagree by more than Tukey's c in bearing sigmas, RMS, are left out), then
// PnP (RANSAC at c pixel sigmas, refinement). `valid` marks the PnP inliers;
// observation_used stays empty (all observations). kTooFewTracks with fewer
// than min_inliers triangulated tracks, kInitializationFailed when PnP fails.
BundleInit InitializeFromPanoramas(const BundleInput& input, const BundleOptions& options);

struct BundleResult {
  BundleStatus status = BundleStatus::kTooFewTracks;
  Eigen::Matrix3d enu_from_cam = Eigen::Matrix3d::Identity();
  Eigen::Vector3d center_enu = Eigen::Vector3d::Zero();
  std::vector<PanoPose> panoramas;          // Adjusted poses.
  std::vector<Eigen::Matrix<double, 6, 1>> pano_deltas;  // [delta_rot (rad), delta_center (m)].
  std::vector<Eigen::Vector3d> points_enu;  // One per track (initial value where unused).
  std::vector<bool> used;                   // Track entered the problem.
  std::vector<bool> inlier;                 // Phone and at least one panorama observation within c.
  std::vector<int> pano_inliers;            // Inlier panorama observations per panorama.
  int num_inliers = 0;
  double rms_reprojection_px = 0.0;         // Phone observations of the inlier tracks.
  // The variance of unit weight of the image observations: the inliers'
  // squared whitened residuals (phone and inlier panorama observations) over
  // the redundancy, corrected for Tukey's cut at c (a Gaussian's residuals
  // within c have less spread). 1 when the noise is as pixel_sigma_px and
  // bearing_sigma_rad say; NaN without redundancy. redundancy: observations
  // (2 per inlier observation) minus unknowns (6 for the phone, 3 per inlier
  // point, 6 per panorama with an inlier observation unless they are held).
  double variance_factor = std::nan("");
  int redundancy = 0;
  // The factor the image observations' variances carry in center_covariance:
  // 1, or with scale_covariance the variance factor shrunk towards 1
  // (BundleOptions::variance_prior_dof).
  double covariance_scale = 1.0;
  double initial_cost = 0.0;                // Ceres cost at the start and end of the last stage.
  double final_cost = 0.0;
  int iterations = 0;                       // Over all stages.
  bool covariance_ok = false;
  // Phone centre covariance (ENU, m^2), NaN unless covariance_ok. With a pano
  // prior it accounts for the panoramas' uncertainty; without one (or with
  // fix_panoramas) it is conditional on the adjusted panorama poses.
  Eigen::Matrix3d center_covariance = Eigen::Matrix3d::Constant(std::nan(""));
  // Per panorama, d(center_enu) / d(its metadata centre) at the solution (3 x
  // 3, linearised): how far the phone moves when that panorama's metadata
  // moves, the data held. Sigma[centre, delta] times the prior's information
  // on the panorama centre as the solve weighed it (a Cauchy position prior:
  // scaled by rho'). Zero for a panorama without observations or prior; NaN
  // unless covariance_ok and the bundle has a panorama position prior.
  std::vector<Eigen::Matrix3d> pano_center_sensitivity;
};

// Solves the local bundle from an initial phone pose and one initial point
// per track (`valid` marks the tracks to use; `observation_used`, when not
// empty, the panorama observations, as BundleInit gives them). Throws
// std::invalid_argument on malformed input or options; bad geometry is a
// status.
BundleResult SolveLocalBundle(const BundleInput& input, const Eigen::Matrix3d& enu_from_cam,
                              const Eigen::Vector3d& center_enu, const std::vector<Eigen::Vector3d>& points_enu,
                              const std::vector<bool>& valid, const BundleOptions& options,
                              const std::vector<std::vector<bool>>& observation_used = {});

}  // namespace gsvloc

#endif  // GSVLOC_LOCAL_BUNDLE_H_
