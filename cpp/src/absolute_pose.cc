#include "gsvloc/absolute_pose.h"

#include <cmath>
#include <sstream>
#include <stdexcept>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>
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
    result.status = PnpStatus::kDegenerateGeometry;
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
