#include "gsvloc/camera.h"

#include <cstdlib>

#include <cmath>
#include <sstream>
#include <stdexcept>

#include "gsvloc/geometry.h"

namespace gsvloc {
namespace {

bool Fail(std::string* error, const std::string& message) {
  if (error != nullptr) *error = message;
  return false;
}

}  // namespace

Camera Camera::FromFov(double hfov_deg, int width, int height) {
  if (!std::isfinite(hfov_deg) || hfov_deg <= 0.0 || hfov_deg >= 180.0) {
    std::ostringstream msg;
    msg << "Camera.from_fov: hfov_deg must be finite and in (0, 180) (got "
        << hfov_deg << ")";
    throw std::invalid_argument(msg.str());
  }
  if (width <= 0 || height <= 0) {
    std::ostringstream msg;
    msg << "Camera.from_fov: width and height must be positive (got "
        << width << "x" << height << ")";
    throw std::invalid_argument(msg.str());
  }
  if (width > kMaxSidePx || height > kMaxSidePx) {
    std::ostringstream msg;
    msg << "Camera.from_fov: width and height must be at most " << kMaxSidePx << " (got " << width << "x"
        << height << ")";
    throw std::invalid_argument(msg.str());
  }
  Camera camera;
  camera.fx = 0.5 * width / std::tan(0.5 * hfov_deg * kDegToRad);
  camera.fy = camera.fx;
  camera.cx = 0.5 * (width - 1);
  camera.cy = 0.5 * (height - 1);
  camera.width = width;
  camera.height = height;
  std::string error;
  if (!camera.Check(&error)) throw std::invalid_argument("Camera.from_fov: " + error);
  return camera;
}

double Camera::HfovDeg() const {
  const double left = (cx + 0.5) / fx;
  const double right = (width - 0.5 - cx) / fx;
  return (std::atan(left) + std::atan(right)) / kDegToRad;
}

double Camera::VfovDeg() const {
  const double top = (cy + 0.5) / fy;
  const double bottom = (height - 0.5 - cy) / fy;
  return (std::atan(top) + std::atan(bottom)) / kDegToRad;
}

bool Camera::Check(std::string* error) const {
  if (!std::isfinite(fx) || !std::isfinite(fy) || !std::isfinite(cx) ||
      !std::isfinite(cy)) {
    return Fail(error, "fx, fy, cx and cy must be finite");
  }
  if (fx <= 0.0 || fy <= 0.0) {
    std::ostringstream msg;
    msg << "fx and fy must be positive (got fx=" << fx << ", fy=" << fy << ")";
    return Fail(error, msg.str());
  }
  if (width <= 0 || height <= 0) {
    std::ostringstream msg;
    msg << "width and height must be positive (got " << width << "x" << height
        << ")";
    return Fail(error, msg.str());
  }
  if (width > kMaxSidePx || height > kMaxSidePx) {
    std::ostringstream msg;
    msg << "width and height must be at most " << kMaxSidePx << " (got " << width << "x" << height << ")";
    return Fail(error, msg.str());
  }
  // Rays are computed in float: keep every ray term well inside its range.
  if (fx < 1e-6 || fy < 1e-6 || fx > 1e12 || fy > 1e12 || std::abs(cx) > 1e9 || std::abs(cy) > 1e9) {
    std::ostringstream msg;
    msg << "fx and fy must be in [1e-6, 1e12] and |cx|, |cy| at most 1e9 (got fx=" << fx << ", fy=" << fy
        << ", cx=" << cx << ", cy=" << cy << ")";
    return Fail(error, msg.str());
  }
  return true;
}

}  // namespace gsvloc
