#include "gsvloc/geometry.h"

#include <cmath>

#include <Eigen/Geometry>

namespace gsvloc {

Eigen::Matrix3d EnuFromVirtualCam(double heading_deg, double pitch_deg,
                                  double roll_deg) {
  const double h = heading_deg * kDegToRad;
  const double p = pitch_deg * kDegToRad;
  const double r = roll_deg * kDegToRad;
  const Eigen::Vector3d right(std::cos(h), -std::sin(h), 0.0);
  const Eigen::Vector3d forward(std::sin(h) * std::cos(p),
                                std::cos(h) * std::cos(p), std::sin(p));
  const Eigen::Vector3d down = -right.cross(forward);
  Eigen::Matrix3d enu_from_level;
  enu_from_level << right, down, forward;
  Eigen::Matrix3d roll;
  roll << std::cos(r), -std::sin(r), 0.0,  //
      std::sin(r), std::cos(r), 0.0,       //
      0.0, 0.0, 1.0;
  return enu_from_level * roll;
}

Eigen::Vector2d PanoPixelFromEnuDirection(const Eigen::Vector3d& dir_enu,
                                          int pano_width, int pano_height,
                                          double pano_heading_deg) {
  const double azimuth_deg = std::atan2(dir_enu.x(), dir_enu.y()) * kRadToDeg;
  const double elevation_deg =
      std::atan2(dir_enu.z(), std::hypot(dir_enu.x(), dir_enu.y())) *
      kRadToDeg;
  double rel = azimuth_deg - pano_heading_deg;
  rel -= 360.0 * std::floor((rel + 180.0) / 360.0);
  return Eigen::Vector2d(rel / 360.0 * pano_width + 0.5 * pano_width - 0.5,
                         (90.0 - elevation_deg) / 180.0 * pano_height - 0.5);
}

Eigen::Vector3d EnuDirectionFromPanoPixel(const Eigen::Vector2d& uv,
                                          int pano_width, int pano_height,
                                          double pano_heading_deg) {
  const double azimuth =
      ((uv.x() + 0.5 - 0.5 * pano_width) / pano_width * 360.0 +
       pano_heading_deg) *
      kDegToRad;
  const double elevation =
      (90.0 - (uv.y() + 0.5) / pano_height * 180.0) * kDegToRad;
  return Eigen::Vector3d(std::cos(elevation) * std::sin(azimuth),
                         std::cos(elevation) * std::cos(azimuth),
                         std::sin(elevation));
}

Eigen::Matrix3d EnuFromPano(double heading_deg, double pitch_deg,
                            double roll_deg) {
  return EnuFromVirtualCam(heading_deg, pitch_deg, roll_deg) *
         EnuFromVirtualCam(0.0, 0.0, 0.0).transpose();
}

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

}  // namespace gsvloc
