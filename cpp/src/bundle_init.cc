// The local bundle's initialisation: the phone pose and the points from
// 8-point essential matrices and triangulation (InitializeLocalBundle), or
// from points triangulated by panoramas held fixed and PnP
// (InitializeFromPanoramas).
#include "gsvloc/local_bundle.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

#include "gsvloc/absolute_pose.h"
#include "gsvloc/relative_pose.h"
#include "gsvloc/triangulation.h"
#include "local_bundle_internal.h"

namespace gsvloc {
namespace {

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

// Whether a start centre lies outside the phone prior's gate (never without
// a prior or with the gate off).
bool OutsidePriorGate(const BundleInput& input, const BundleOptions& options, const Eigen::Vector3d& center_enu) {
  if (input.prior_position_sigma_m <= 0.0 || options.max_start_prior_sigmas <= 0.0) return false;
  const double distance = (center_enu - input.prior_center_enu).head<2>().norm();
  return distance > options.max_start_prior_sigmas * input.prior_position_sigma_m;
}

}  // namespace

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
  // A PnP start far outside the prior comes from points that the panoramas'
  // metadata errors put in the wrong place; the pair's own start is used then,
  // if it lies inside the gate.
  const bool use_pnp = pnp.status == PnpStatus::kOk && !OutsidePriorGate(input, options, pnp.center_enu);
  if (!use_pnp && (source < 0 || OutsidePriorGate(input, options, init.center_enu))) {
    init.status = BundleStatus::kInitializationFailed;
    return init;
  }
  if (use_pnp) {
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
  if (pnp.status != PnpStatus::kOk || OutsidePriorGate(input, options, pnp.center_enu)) {
    init.status = BundleStatus::kInitializationFailed;
    return init;
  }
  for (const int t : inliers) init.valid[t] = true;
  init.enu_from_cam = pnp.enu_from_cam;
  init.center_enu = pnp.center_enu;
  init.status = BundleStatus::kOk;
  return init;
}

}  // namespace gsvloc
