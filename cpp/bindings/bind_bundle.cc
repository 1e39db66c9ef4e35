// Python bindings of gsvloc/bundle.h: triangulation, PnP and the local bundle
// adjustment (gsvloc.BundleOptions, BundleInit, BundleResult, LocalBundle).
#include "bindings.h"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "gsvloc/bundle.h"
#include "gsvloc/camera.h"
#include "gsvloc/relative_pose.h"

#include "helpers.h"

namespace gsvloc {
namespace bindings {
namespace {

// BundleInput from the COO-style arrays of LocalBundle's constructor.
BundleInput BundleInputFrom(const Camera& camera, const py::object& centers_obj, const py::object& rotations_obj,
                            const py::object& pixels_obj, const py::object& obs_track_obj,
                            const py::object& obs_pano_obj, const py::object& obs_bearings_obj,
                            const py::object& prior_obj, double prior_sigma) {
  const char* fn = "LocalBundle";
  const auto centers = RowsArray::ensure(centers_obj);
  const auto rotations = RowsArray::ensure(rotations_obj);
  if (!centers || !rotations || centers.ndim() != 2 || centers.shape(1) != 3 || rotations.ndim() != 3 ||
      rotations.shape(0) != centers.shape(0) || rotations.shape(1) != 3 || rotations.shape(2) != 3) {
    throw std::invalid_argument(std::string(fn) +
                                ": pano_centers_enu (P, 3) and enu_from_pano (P, 3, 3) must be float arrays with the "
                                "same P");
  }
  BundleInput input;
  input.camera = camera;
  const py::ssize_t num_panos = centers.shape(0);
  input.panoramas.resize(num_panos);
  for (py::ssize_t i = 0; i < num_panos; ++i) {
    const Eigen::Matrix3d r = RotationAt(rotations, i, fn, "enu_from_pano[" + std::to_string(i) + "]");
    input.panoramas[i].enu_from_pano = Eigen::Quaterniond(r).normalized();
    input.panoramas[i].center_enu = Eigen::Vector3d(centers.at(i, 0), centers.at(i, 1), centers.at(i, 2));
  }
  const auto pixels = RowsArray::ensure(pixels_obj);
  if (!pixels || pixels.ndim() != 2 || pixels.shape(1) != 2) {
    throw std::invalid_argument(std::string(fn) + ": pixels must be an (M, 2) float array");
  }
  const py::ssize_t num_tracks = pixels.shape(0);
  const auto obs_bearings = RowsArray::ensure(obs_bearings_obj);
  if (!obs_bearings || obs_bearings.ndim() != 2 || obs_bearings.shape(1) != 3) {
    throw std::invalid_argument(std::string(fn) + ": obs_bearings must be a (K, 3) float array");
  }
  const py::ssize_t k = obs_bearings.shape(0);
  const auto obs_track = VectorOf<std::int64_t>(obs_track_obj, fn, "obs_track", k, 0, "obs_bearings");
  const auto obs_pano = VectorOf<std::int64_t>(obs_pano_obj, fn, "obs_pano", k, 0, "obs_bearings");
  input.tracks.resize(num_tracks);
  for (py::ssize_t t = 0; t < num_tracks; ++t) input.tracks[t].pixel = Eigen::Vector2d(pixels.at(t, 0), pixels.at(t, 1));
  for (py::ssize_t i = 0; i < k; ++i) {
    if (obs_track[i] < 0 || obs_track[i] >= num_tracks || obs_pano[i] < 0 || obs_pano[i] >= num_panos) {
      throw std::invalid_argument(std::string(fn) + ": observation " + std::to_string(i) +
                                  " names a track or panorama out of range");
    }
    BundleTrack& track = input.tracks[obs_track[i]];
    track.panoramas.push_back(static_cast<int>(obs_pano[i]));
    track.bearings.emplace_back(obs_bearings.at(i, 0), obs_bearings.at(i, 1), obs_bearings.at(i, 2));
  }
  input.prior_center_enu = Vector3From(prior_obj, fn, "prior_center_enu");
  input.prior_position_sigma_m = prior_sigma;
  input.Check(fn);
  return input;
}

}  // namespace

void BindBundle(py::module_& m) {
  py::class_<gsvloc::Triangulation>(m, "Triangulation", R"doc(
A point triangulated from panoramas with fixed poses.

Convention:
    status: "ok", "too_few_rays", "low_parallax", "behind" or "not_converged";
    point_enu only means something when status is "ok". rms_angle_rad is the
    RMS angular error of the rays at the point; parallax_deg the largest
    angle between two rays.
)doc")
      .def_property_readonly("status", [](const gsvloc::Triangulation& t) { return gsvloc::ToString(t.status); })
      .def_readonly("point_enu", &gsvloc::Triangulation::point_enu)
      .def_readonly("rms_angle_rad", &gsvloc::Triangulation::rms_angle_rad)
      .def_readonly("parallax_deg", &gsvloc::Triangulation::parallax_deg);

  BindOptions<gsvloc::TriangulationOptions>(m, "TriangulationOptions", R"doc(
Options of triangulate_from_panoramas. Build from keyword arguments or a dict.
)doc")
      .def_readwrite("min_parallax_deg", &gsvloc::TriangulationOptions::min_parallax_deg,
                     "The largest angle between two rays must exceed this, degrees.")
      .def_readwrite("max_iterations", &gsvloc::TriangulationOptions::max_iterations,
                     "Ceres iterations of the angular refinement.");

  m.def("triangulate_from_panoramas",
        [](const py::object& centers_obj, const py::object& rotations_obj, const py::object& bearings_obj,
           const py::object& options_obj) {
          const char* fn = "triangulate_from_panoramas";
          const auto centers = RowsArray::ensure(centers_obj);
          const auto rotations = RowsArray::ensure(rotations_obj);
          const auto bearings = RowsArray::ensure(bearings_obj);
          if (!centers || !rotations || !bearings || centers.ndim() != 2 || centers.shape(1) != 3 ||
              rotations.ndim() != 3 || rotations.shape(1) != 3 || rotations.shape(2) != 3 ||
              bearings.ndim() != 2 || bearings.shape(1) != 3 || rotations.shape(0) != centers.shape(0) ||
              bearings.shape(0) != centers.shape(0)) {
            throw std::invalid_argument(std::string(fn) +
                                        ": centers_enu (N, 3), enu_from_pano (N, 3, 3) and bearings (N, 3) "
                                        "must be float arrays with the same N");
          }
          std::vector<gsvloc::PanoPose> poses(centers.shape(0));
          std::vector<Eigen::Vector3d> rays(centers.shape(0));
          for (py::ssize_t i = 0; i < centers.shape(0); ++i) {
            const Eigen::Matrix3d r =
                RotationAt(rotations, i, fn, "enu_from_pano[" + std::to_string(i) + "]");
            poses[i].enu_from_pano = Eigen::Quaterniond(r);
            poses[i].center_enu = Eigen::Vector3d(centers.at(i, 0), centers.at(i, 1), centers.at(i, 2));
            rays[i] = Eigen::Vector3d(bearings.at(i, 0), bearings.at(i, 1), bearings.at(i, 2));
          }
          const auto options =
              OptionsFrom<gsvloc::TriangulationOptions>(options_obj, fn, "TriangulationOptions");
          return gsvloc::TriangulateFromPanoramas(poses, rays, options);
        },
        py::arg("centers_enu"), py::arg("enu_from_pano"), py::arg("bearings"), py::arg("options") = py::none(),
        R"doc(
Triangulate one point seen by panoramas whose poses are fixed.

Minimises the angular error on the panoramas' spheres (Ceres), starting from
the rays' least-squares midpoint.

Args:
    centers_enu: (N, 3) panorama centres, ENU metres.
    enu_from_pano: (N, 3, 3) rotations from each panorama's own frame to ENU
        (gsvloc.enu_from_pano).
    bearings: (N, 3) unit directions in each panorama's own frame
        (enu_direction_from_pano_pixel(uv, W, H, 0)).
    options: gsvloc.TriangulationOptions, a dict of its fields, or None.

Returns:
    gsvloc.Triangulation; bad geometry is a status, never an exception.
)doc");

  py::class_<gsvloc::PnpResult>(m, "PnpResult", R"doc(
The phone camera's pose from 3D-2D correspondences.

Convention:
    status: "ok", "too_few_points", "degenerate_geometry" or "too_few_inliers".
    enu_from_cam: (3, 3) rotation, OpenCV camera axes to ENU; center_enu: the
    camera centre, metres; inliers: indices into the correspondences;
    rms_reprojection_px over the inliers after refinement.
)doc")
      .def_property_readonly("status", [](const gsvloc::PnpResult& r) { return gsvloc::ToString(r.status); })
      .def_readonly("enu_from_cam", &gsvloc::PnpResult::enu_from_cam)
      .def_readonly("center_enu", &gsvloc::PnpResult::center_enu)
      .def_property_readonly("inliers", [](const gsvloc::PnpResult& r) {
        return ArrayOf(r.inliers, {static_cast<py::ssize_t>(r.inliers.size())});
      })
      .def_readonly("rms_reprojection_px", &gsvloc::PnpResult::rms_reprojection_px);

  BindOptions<gsvloc::PnpOptions>(m, "PnpOptions", R"doc(
Options of estimate_camera_pose (LO-RANSAC with 3-point P3P samples, or
OpenCV's EPnP RANSAC, then Levenberg-Marquardt on the inliers). Build from
keyword arguments or a dict.
)doc")
      .def_readwrite("ransac_threshold_px", &gsvloc::PnpOptions::ransac_threshold_px,
                     "Reprojection error of a RANSAC inlier, pixels.")
      .def_readwrite("confidence", &gsvloc::PnpOptions::confidence,
                     "RANSAC confidence, in (0, 1): the adaptive stopping rule's.")
      .def_readwrite("max_iterations", &gsvloc::PnpOptions::max_iterations, "RANSAC iterations at most.")
      .def_readwrite("min_inliers", &gsvloc::PnpOptions::min_inliers, "Fewer inliers is status too_few_inliers.")
      .def_property(
          "minimal_solver", [](const gsvloc::PnpOptions& o) { return gsvloc::ToString(o.minimal_solver); },
          [](gsvloc::PnpOptions& o, const std::string& name) {
            o.minimal_solver = gsvloc::PnpMinimalSolverFromString(name);
          },
          "'p3p': P3P (Grunert's) on 3-point samples in an LO-MSAC loop with the adaptive stopping rule (default); "
          "'epnp': OpenCV's solvePnPRansac with EPnP on 5-point samples.")
      .def_readwrite("local_iterations", &gsvloc::PnpOptions::local_iterations,
                     "p3p: Gauss-Newton refits of each new best model on its inliers, kept while they lower the "
                     "MSAC cost (0: plain MSAC).")
      .def_readwrite("seed", &gsvloc::PnpOptions::seed, "p3p: sampling seed; results are deterministic.");

  m.def("estimate_camera_pose",
        [](const py::object& points_obj, const py::object& pixels_obj, const Camera& camera,
           const py::object& options_obj) {
          const auto points = RowsArray::ensure(points_obj);
          const auto pixels = RowsArray::ensure(pixels_obj);
          if (!points || !pixels || points.ndim() != 2 || points.shape(1) != 3 || pixels.ndim() != 2 ||
              pixels.shape(1) != 2 || points.shape(0) != pixels.shape(0)) {
            throw std::invalid_argument(
                "estimate_camera_pose: points_enu (N, 3) and pixels (N, 2) must be float arrays with the same N");
          }
          std::vector<Eigen::Vector3d> p(points.shape(0));
          std::vector<Eigen::Vector2d> q(points.shape(0));
          for (py::ssize_t i = 0; i < points.shape(0); ++i) {
            p[i] = Eigen::Vector3d(points.at(i, 0), points.at(i, 1), points.at(i, 2));
            q[i] = Eigen::Vector2d(pixels.at(i, 0), pixels.at(i, 1));
          }
          const auto options = OptionsFrom<gsvloc::PnpOptions>(options_obj, "estimate_camera_pose", "PnpOptions");
          py::gil_scoped_release release;
          return gsvloc::EstimateCameraPose(p, q, camera, options);
        },
        py::arg("points_enu"), py::arg("pixels"), py::arg("camera"), py::arg("options") = py::none(), R"doc(
The camera pose from 3D points (ENU) and their pixels: RANSAC (by default
LO-MSAC on 3-point P3P samples with the adaptive stopping rule) and
Levenberg-Marquardt refinement on the inliers (C++).
Inliers on a line are status degenerate_geometry.

Args:
    points_enu: (N, 3) points, ENU metres. pixels: (N, 2) their pixels.
    camera: gsvloc.Camera.
    options: gsvloc.PnpOptions, a dict of its fields, or None (defaults).

Returns:
    gsvloc.PnpResult; bad geometry is a status, never an exception.
)doc");

  m.def("refine_relative_motion",
        [](const py::object& rotation_obj, const py::object& translation_obj, const py::object& xy_a_obj,
           const py::object& xy_b_obj, const Camera& camera, double max_error_px, int max_rounds) {
          const char* fn = "refine_relative_motion";
          const Eigen::Matrix3d r = RotationFrom(rotation_obj, fn, "rotation");
          const Eigen::Vector3d t = Vector3From(translation_obj, fn, "translation_dir");
          const auto a = RowsArray::ensure(xy_a_obj);
          const auto b = RowsArray::ensure(xy_b_obj);
          if (!a || !b || a.ndim() != 2 || a.shape(1) != 2 || b.ndim() != 2 || b.shape(1) != 2 ||
              a.shape(0) != b.shape(0)) {
            throw std::invalid_argument(std::string(fn) + ": xy_a and xy_b must be (N, 2) float arrays of the same N");
          }
          std::vector<Eigen::Vector2d> pa(a.shape(0)), pb(a.shape(0));
          for (py::ssize_t i = 0; i < a.shape(0); ++i) {
            pa[i] = Eigen::Vector2d(a.at(i, 0), a.at(i, 1));
            pb[i] = Eigen::Vector2d(b.at(i, 0), b.at(i, 1));
          }
          gsvloc::RefinedMotion refined;
          {
            py::gil_scoped_release release;
            refined = gsvloc::RefineRelativeMotion(r, t, pa, pb, camera, max_error_px, max_rounds);
          }
          py::array_t<bool> inliers(static_cast<py::ssize_t>(refined.inliers.size()));
          auto flags = inliers.mutable_unchecked<1>();
          for (py::ssize_t i = 0; i < flags.shape(0); ++i) flags(i) = refined.inliers[i];
          return py::make_tuple(Eigen::Matrix3d(refined.rotation), Eigen::Vector3d(refined.translation), inliers);
        },
        py::arg("rotation"), py::arg("translation_dir"), py::arg("xy_a"), py::arg("xy_b"), py::arg("camera"),
        py::arg("max_error_px") = 1.0, py::arg("max_rounds") = 10, R"doc(
A relative motion refined on all its inliers: least squares on the Sampson
distances in pixels (C++; gsvloc.vo.refine_relative_motion checks the inputs
and documents the method).

Args:
    rotation, translation_dir: (3, 3) and (3,) the starting cam_b_from_cam_a.
    xy_a, xy_b: (N, 2) pixels of the tracks in images a and b.
    camera: gsvloc.Camera.
    max_error_px: Sampson distance of an inlier, pixels (> 0).
    max_rounds: at most this many rounds of inlier selection (>= 0).

Returns:
    (rotation (3, 3), unit translation (3,), inliers (N,) bool).
)doc");

  BindOptions<gsvloc::BundleOptions>(m, "BundleOptions", R"doc(
Options of the local bundle adjustment (gsvloc.LocalBundle), with the
paper's defaults (no panorama prior).

Build from keyword arguments or a dict; an unknown key raises TypeError
naming the closest field; check() raises ValueError on an invalid value.
Each field's docstring gives its units.
)doc")
      .def_readwrite("position_bound_m", &gsvloc::BundleOptions::position_bound_m,
                     "Ceres bound on each ENU coordinate of a panorama centre's change from its metadata, metres.")
      .def_readwrite("rotation_bound_deg", &gsvloc::BundleOptions::rotation_bound_deg,
                     "Ceres bound on each component of a panorama's rotation change (ENU rotation vector), degrees.")
      .def_readwrite("pano_position_sigma_m", &gsvloc::BundleOptions::pano_position_sigma_m,
                     "Gaussian prior of the panorama centres on their metadata, metres; 0 switches it off.")
      .def_readwrite("pano_heading_sigma_deg", &gsvloc::BundleOptions::pano_heading_sigma_deg,
                     "Gaussian prior of the panorama headings on their metadata, degrees; 0 switches it off.")
      .def_readwrite("pano_tilt_sigma_deg", &gsvloc::BundleOptions::pano_tilt_sigma_deg,
                     "Prior on panorama pitch and roll, degrees; used when a panorama prior is on.")
      .def_readwrite("pano_position_cauchy_sigmas", &gsvloc::BundleOptions::pano_position_cauchy_sigmas,
                     "> 0: a Cauchy loss on the panorama position prior, its scale in sigmas (a panorama whose"
                     " metadata is metres off then weighs little and follows its rays); 0: Gaussian.")
      .def_readwrite("pixel_sigma_px", &gsvloc::BundleOptions::pixel_sigma_px,
                     "Sigma of a phone-frame observation, pixels.")
      .def_readwrite("bearing_sigma_rad", &gsvloc::BundleOptions::bearing_sigma_rad,
                     "Sigma of a panorama observation (angle on the sphere), radians; pixel_sigma_px / f of the view"
                     " weighs a pixel alike in both.")
      .def_readwrite("tukey_c", &gsvloc::BundleOptions::tukey_c,
                     "Tukey biweight constant on the whitened residual norm, in sigmas (3).")
      .def_readwrite("initial_scale", &gsvloc::BundleOptions::initial_scale,
                     "Graduated robustness: the first stage's Tukey constant is tukey_c * initial_scale.")
      .def_readwrite("num_stages", &gsvloc::BundleOptions::num_stages,
                     "Graduated robustness: solves whose Tukey constant shrinks geometrically to tukey_c (1: one "
                     "solve at tukey_c).")
      .def_readwrite("fix_panoramas", &gsvloc::BundleOptions::fix_panoramas,
                     "Hold the panoramas at their metadata (the fixed-pose bundle).")
      .def_readwrite("fix_points", &gsvloc::BundleOptions::fix_points,
                     "Hold the points at their initial values.")
      .def_property(
          "linear_solver", [](const gsvloc::BundleOptions& o) { return gsvloc::ToString(o.linear_solver); },
          [](gsvloc::BundleOptions& o, const std::string& name) {
            o.linear_solver = gsvloc::BundleLinearSolverFromString(name);
          },
          "Ceres linear solver: 'dense_schur', 'sparse_schur', 'iterative_schur', 'dense_qr' or "
          "'sparse_normal_cholesky'.")
      .def_readwrite("max_iterations", &gsvloc::BundleOptions::max_iterations,
                     "Ceres iterations per stage.")
      .def_readwrite("num_threads", &gsvloc::BundleOptions::num_threads,
                     "Ceres threads.")
      .def_readwrite("compute_covariance", &gsvloc::BundleOptions::compute_covariance,
                     "Compute the phone centre's covariance (ceres::Covariance).")
      .def_readwrite("scale_covariance", &gsvloc::BundleOptions::scale_covariance,
                     "Weigh the image observations in the covariance with the variance of unit weight their "
                     "residuals show (BundleResult.covariance_scale), not with pixel_sigma_px and "
                     "bearing_sigma_rad as given; the priors keep their sigmas.")
      .def_readwrite("variance_prior_dof", &gsvloc::BundleOptions::variance_prior_dof,
                     "scale_covariance: the given sigmas count as this many degrees of freedom next to the "
                     "fit's redundancy r: covariance_scale = (dof + r * variance_factor) / (dof + r).")
      .def_readwrite("min_inliers", &gsvloc::BundleOptions::min_inliers,
                     "Fewer inlier tracks is status too_few_inliers.")
      .def_readwrite("min_depth_m", &gsvloc::BundleOptions::min_depth_m,
                     "Points nearer the initial phone pose (or behind it) are dropped, metres.")
      .def_readwrite("min_spread_ratio", &gsvloc::BundleOptions::min_spread_ratio,
                     "Degeneracy: the inliers' second principal spread (pixels in the frame, points in 3D) must be "
                     "at least this fraction of the first.")
      .def_readwrite("max_position_sigma_m", &gsvloc::BundleOptions::max_position_sigma_m,
                     "Degeneracy: the centre's largest 1-sigma (when the covariance is computed) must not exceed "
                     "this, metres.")
      .def_readwrite("essential_threshold_px", &gsvloc::BundleOptions::essential_threshold_px,
                     "initialize(): Sampson error of an 8-point RANSAC inlier, pixels in the phone frame.")
      .def_readwrite("essential_iterations", &gsvloc::BundleOptions::essential_iterations,
                     "initialize(): RANSAC iterations per (frame, panorama) pair.")
      .def_readwrite("max_start_prior_sigmas", &gsvloc::BundleOptions::max_start_prior_sigmas,
                     "initialize(): a start further from the phone prior than this many of its sigmas "
                     "(horizontally) is not used (PnP falls back to the best pair's start, else the "
                     "initialisation fails); 3.72 is the 99.9 % gate of 2 degrees of freedom; 0: off.")
      .def_readwrite("min_pair_matches", &gsvloc::BundleOptions::min_pair_matches,
                     "initialize(): a pair needs this many tracks (and inliers) for an essential matrix.")
      .def_readwrite("seed", &gsvloc::BundleOptions::seed,
                     "RANSAC seed; results are deterministic.");

  py::class_<gsvloc::BundleInit>(m, "BundleInit", R"doc(
Initial phone pose and points of a local bundle (LocalBundle.initialize).

Convention:
    status: "ok", "too_few_tracks" or "initialization_failed".
    enu_from_cam (3, 3) (OpenCV camera axes) and center_enu (3,), metres.
    points_enu (M, 3) with valid (M,) bool per track; pair_inliers (P,) the
    essential-matrix inliers of each (frame, panorama) pair, 0 where it failed.
    reference_panorama: index of the panorama with the most tracks.
)doc")
      .def_property_readonly("status", [](const gsvloc::BundleInit& r) { return gsvloc::ToString(r.status); })
      .def_readonly("reference_panorama", &gsvloc::BundleInit::reference_panorama)
      .def_readonly("enu_from_cam", &gsvloc::BundleInit::enu_from_cam)
      .def_readonly("center_enu", &gsvloc::BundleInit::center_enu)
      .def_property_readonly("points_enu", [](const gsvloc::BundleInit& r) { return PointsArray(r.points_enu); })
      .def_property_readonly("valid", [](const gsvloc::BundleInit& r) { return BoolArray(r.valid); })
      .def_property_readonly("pair_inliers", [](const gsvloc::BundleInit& r) {
        return ArrayOf(r.pair_inliers, {static_cast<py::ssize_t>(r.pair_inliers.size())});
      })
      .def_property_readonly("num_observations_used", [](const gsvloc::BundleInit& r) {
        size_t n = 0;
        for (const auto& t : r.observation_used) n += std::count(t.begin(), t.end(), true);
        return n;
      });

  py::class_<gsvloc::BundleResult>(m, "BundleResult", R"doc(
The solved local bundle.

Convention:
    status: "ok", "too_few_tracks", "solver_failed", "too_few_inliers" or
    "degenerate_geometry"; the
    pose means something only when it is "ok". enu_from_cam (3, 3), center_enu
    (3,) ENU metres; center_covariance (3, 3) m^2 (NaN unless covariance_ok;
    conditional on the panoramas unless a pano prior is on).
    pano_centers_enu (P, 3), enu_from_pano (P, 3, 3): adjusted panoramas;
    pano_deltas (P, 6): [ENU rotation vector (rad), centre change (m)].
    pano_center_sensitivity (P, 3, 3): d center_enu / d each panorama's
    metadata centre, linearised at the solution (zero for a panorama with no
    observation; NaN unless covariance_ok with a pano position prior).
    points_enu (M, 3); used, inlier (M,) bool; pano_inliers (P,) int.
    rms_reprojection_px over the inlier tracks' phone observations;
    variance_factor: the variance of unit weight of the inliers' image
    observations (their squared whitened residuals over the redundancy,
    corrected for Tukey's cut; 1 when the noise is as the sigmas say, NaN
    without redundancy); redundancy: observations minus unknowns;
    covariance_scale: the factor the image observations' variances carry in
    center_covariance (1 unless scale_covariance);
    initial_cost, final_cost of the last stage (Ceres' 1/2 sum rho);
    iterations over all stages.
)doc")
      .def_property_readonly("status", [](const gsvloc::BundleResult& r) { return gsvloc::ToString(r.status); })
      .def_readonly("enu_from_cam", &gsvloc::BundleResult::enu_from_cam)
      .def_readonly("center_enu", &gsvloc::BundleResult::center_enu)
      .def_readonly("center_covariance", &gsvloc::BundleResult::center_covariance)
      .def_readonly("covariance_ok", &gsvloc::BundleResult::covariance_ok)
      .def_property_readonly("pano_centers_enu", [](const gsvloc::BundleResult& r) {
        std::vector<Eigen::Vector3d> c;
        for (const auto& p : r.panoramas) c.push_back(p.center_enu);
        return PointsArray(c);
      })
      .def_property_readonly("pano_center_sensitivity",
                             [](const gsvloc::BundleResult& r) { return MatricesArray(r.pano_center_sensitivity); })
      .def_property_readonly("enu_from_pano", [](const gsvloc::BundleResult& r) {
        std::vector<Eigen::Matrix3d> rotations;
        for (const auto& p : r.panoramas) rotations.push_back(p.enu_from_pano.toRotationMatrix());
        return MatricesArray(rotations);
      })
      .def_property_readonly("pano_deltas", [](const gsvloc::BundleResult& r) {
        py::array_t<double> out({static_cast<py::ssize_t>(r.pano_deltas.size()), py::ssize_t{6}});
        double* d = out.mutable_data();
        for (const auto& v : r.pano_deltas) {
          std::copy(v.data(), v.data() + 6, d);
          d += 6;
        }
        return out;
      })
      .def_property_readonly("points_enu", [](const gsvloc::BundleResult& r) { return PointsArray(r.points_enu); })
      .def_property_readonly("used", [](const gsvloc::BundleResult& r) { return BoolArray(r.used); })
      .def_property_readonly("inlier", [](const gsvloc::BundleResult& r) { return BoolArray(r.inlier); })
      .def_property_readonly("pano_inliers", [](const gsvloc::BundleResult& r) {
        return ArrayOf(r.pano_inliers, {static_cast<py::ssize_t>(r.pano_inliers.size())});
      })
      .def_readonly("num_inliers", &gsvloc::BundleResult::num_inliers)
      .def_readonly("rms_reprojection_px", &gsvloc::BundleResult::rms_reprojection_px)
      .def_readonly("variance_factor", &gsvloc::BundleResult::variance_factor)
      .def_readonly("redundancy", &gsvloc::BundleResult::redundancy)
      .def_readonly("covariance_scale", &gsvloc::BundleResult::covariance_scale)
      .def_readonly("initial_cost", &gsvloc::BundleResult::initial_cost)
      .def_readonly("final_cost", &gsvloc::BundleResult::final_cost)
      .def_readonly("iterations", &gsvloc::BundleResult::iterations);

  py::class_<gsvloc::BundleInput>(m, "LocalBundle", R"doc(
A phone frame's local bundle: its tracks and the panoramas that see them.

Args:
    camera: the phone camera (gsvloc.Camera).
    pano_centers_enu: (P, 3) panorama centres from the metadata, ENU metres.
    enu_from_pano: (P, 3, 3) panorama rotations from the metadata
        (gsvloc.enu_from_pano of heading, pitch, roll).
    pixels: (M, 2) phone-frame pixel of each track.
    obs_track, obs_pano: (K,) integer track and panorama of each panorama
        observation; obs_bearings: (K, 3) its unit direction in the
        panorama's own frame (enu_direction_from_pano_pixel(uv, W, H, 0)).
    prior_center_enu: (3,) the phone's prior centre (EKF or GPS), ENU metres;
        it sets each pair's scale in initialize().
    prior_position_sigma_m: > 0 adds a Gaussian prior on the phone's E, N.

Raises:
    ValueError on shapes, non-finite values, non-unit bearings, indices out
    of range or a panorama named twice by one track.

Convention:
    ENU metres about one origin for every input; OpenCV camera axes. See
    docs/conventions.md and gsvloc/bundle.h for the parameterisation,
    residual weighting and bounds.
)doc")
      .def(py::init(&BundleInputFrom), py::arg("camera"), py::arg("pano_centers_enu"),
           py::arg("enu_from_pano"), py::arg("pixels"), py::arg("obs_track"), py::arg("obs_pano"),
           py::arg("obs_bearings"), py::arg("prior_center_enu"), py::arg("prior_position_sigma_m") = 0.0)
      .def_property_readonly("num_panoramas", [](const gsvloc::BundleInput& b) { return b.panoramas.size(); })
      .def_property_readonly("num_tracks", [](const gsvloc::BundleInput& b) { return b.tracks.size(); })
      .def_property_readonly("num_observations", [](const gsvloc::BundleInput& b) {
        size_t n = 0;
        for (const auto& t : b.tracks) n += t.panoramas.size();
        return n;
      })
      .def(
          "initialize",
          [](const gsvloc::BundleInput& b, const py::object& options_obj) {
            const auto options =
                OptionsFrom<gsvloc::BundleOptions>(options_obj, "LocalBundle.initialize", "BundleOptions");
            py::gil_scoped_release release;
            return gsvloc::InitializeLocalBundle(b, options);
          },
          py::arg("options") = py::none(), R"doc(
Initial phone pose and points from 8-point essential matrices of each
(frame, panorama) pair, recoverPose and triangulation; each point keeps its
estimate with the median distance from the reference panorama.

Returns:
    gsvloc.BundleInit; failures are a status.
)doc")
      .def(
          "initialize_from_panoramas",
          [](const gsvloc::BundleInput& b, const py::object& options_obj) {
            const auto options = OptionsFrom<gsvloc::BundleOptions>(
                options_obj, "LocalBundle.initialize_from_panoramas", "BundleOptions");
            py::gil_scoped_release release;
            return gsvloc::InitializeFromPanoramas(b, options);
          },
          py::arg("options") = py::none(), R"doc(
The fixed-pose strategy's start: tracks seen by two or more panoramas
triangulated with the panoramas at their metadata, then PnP (RANSAC and
refinement). ``valid`` marks the PnP inliers.

Returns:
    gsvloc.BundleInit; "too_few_tracks" or "initialization_failed" on failure.
)doc")
      .def(
          "solve",
          [](const gsvloc::BundleInput& b, const py::object& enu_from_cam_obj, const py::object& center_obj,
             const py::object& points_obj, const py::object& valid_obj, const py::object& options_obj) {
            const char* fn = "LocalBundle.solve";
            const auto options = OptionsFrom<gsvloc::BundleOptions>(options_obj, fn, "BundleOptions");
            const Eigen::Matrix3d r = RotationFrom(enu_from_cam_obj, fn, "enu_from_cam");
            const Eigen::Vector3d c = Vector3From(center_obj, fn, "center_enu");
            const auto m = static_cast<py::ssize_t>(b.tracks.size());
            const auto flat = VectorOf<double>(points_obj, fn, "points_enu", m, 3, "pixels");
            std::vector<Eigen::Vector3d> points(m);
            for (py::ssize_t i = 0; i < m; ++i) points[i] = Eigen::Vector3d(flat[3 * i], flat[3 * i + 1], flat[3 * i + 2]);
            std::vector<bool> valid(m, true);
            if (!valid_obj.is_none()) {
              const auto v = VectorOf<std::uint8_t>(py::array_t<bool>::ensure(valid_obj), fn, "valid", m, 0,
                                                            "pixels");
              for (py::ssize_t i = 0; i < m; ++i) valid[i] = v[i] != 0;
            }
            py::gil_scoped_release release;
            return gsvloc::SolveLocalBundle(b, r, c, points, valid, options);
          },
          py::arg("enu_from_cam"), py::arg("center_enu"), py::arg("points_enu"), py::arg("valid") = py::none(),
          py::arg("options") = py::none(), R"doc(
Solve the local bundle (Ceres, Tukey loss, bounded panorama poses) from an
initial phone pose and one point per track.

Args:
    enu_from_cam: (3, 3) initial phone rotation; center_enu: (3,) centre.
    points_enu: (M, 3) initial points; valid: (M,) bool, the tracks to use
        (all when None).
    options: gsvloc.BundleOptions, a dict of its fields, or None.

Returns:
    gsvloc.BundleResult; bad geometry or a failed solve is a status.
)doc")
      .def(
          "solve_from",
          [](const gsvloc::BundleInput& b, const gsvloc::BundleInit& init, const py::object& options_obj) {
            const char* fn = "LocalBundle.solve_from";
            const auto options = OptionsFrom<gsvloc::BundleOptions>(options_obj, fn, "BundleOptions");
            if (init.points_enu.size() != b.tracks.size()) {
              throw std::invalid_argument(std::string(fn) + ": init belongs to another bundle");
            }
            py::gil_scoped_release release;
            return gsvloc::SolveLocalBundle(b, init.enu_from_cam, init.center_enu, init.points_enu, init.valid,
                                            options, init.observation_used);
          },
          py::arg("init"), py::arg("options") = py::none(), R"doc(
Solve from initialize()'s result, with only the panorama observations its
essential matrices agree with (the usual path).

Returns:
    gsvloc.BundleResult; bad geometry or a failed solve is a status.
)doc");
}

}  // namespace bindings
}  // namespace gsvloc
