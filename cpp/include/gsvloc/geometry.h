// Angle units and the panorama geometry shared by the stages: the rotation
// of a virtual pinhole camera, the panorama pixel <-> ENU direction maps, the
// rotation from a panorama's own frame to ENU, a panorama's pose, and the
// tangent basis of a bearing.
//
// Convention (docs/conventions.md has the figure and a worked example):
//   World: local ENU, x east, y north, z up. Headings are degrees clockwise
//   from true north.
//   Panorama: a world direction with azimuth a (deg clockwise from north) and
//   elevation e (deg, up positive) lands at the continuous pixel
//     u = wrap(a - pano_heading_deg) / 360 * W + W / 2 - 0.5
//     v = (90 - e) / 180 * H - 0.5
//   with wrap() into [-180, 180) and pixel centres at integer coordinates.
//   Virtual camera: heading h, pitch p (positive looks up), roll r. A camera
//   ray is rotated by Rz(r) = [[cos r, -sin r, 0], [sin r, cos r, 0], [0, 0, 1]]
//   and then mapped to ENU by the matrix with columns
//     right   = (cos h, -sin h, 0)
//     down    = -(right x forward)
//     forward = (sin h cos p, cos h cos p, sin p).
#ifndef GSVLOC_GEOMETRY_H_
#define GSVLOC_GEOMETRY_H_

#include <cmath>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace gsvloc {

// Multiply degrees by kDegToRad for radians, radians by kRadToDeg for degrees.
constexpr double kDegToRad = M_PI / 180.0;
constexpr double kRadToDeg = 180.0 / M_PI;

// The rotation that maps virtual-camera rays (OpenCV axes) to ENU, roll
// included.
Eigen::Matrix3d EnuFromVirtualCam(double heading_deg, double pitch_deg,
                                  double roll_deg);

// Continuous panorama pixel (u, v) of an ENU direction (need not be unit).
// u is in [-0.5, W - 0.5) and v in [-0.5, H - 0.5].
Eigen::Vector2d PanoPixelFromEnuDirection(const Eigen::Vector3d& dir_enu,
                                          int pano_width, int pano_height,
                                          double pano_heading_deg);

// Unit ENU direction of the continuous panorama pixel (u, v); the inverse of
// PanoPixelFromEnuDirection.
Eigen::Vector3d EnuDirectionFromPanoPixel(const Eigen::Vector2d& uv,
                                          int pano_width, int pano_height,
                                          double pano_heading_deg);

// Rotation from a panorama's own frame to ENU. In the panorama's frame the
// centre column looks north and row 0 is the zenith; heading, pitch and roll
// rotate that sphere as they rotate the virtual camera above:
// EnuFromPano(h, p, r) = EnuFromVirtualCam(h, p, r) * EnuFromVirtualCam(0, 0, 0)^T.
// A panorama pixel's ENU direction is EnuFromPano(...) times
// EnuDirectionFromPanoPixel(uv, W, H, 0).
Eigen::Matrix3d EnuFromPano(double heading_deg, double pitch_deg,
                            double roll_deg);

// A panorama's pose: the rotation from its own frame (EnuFromPano) to ENU
// and its centre in ENU, metres.
struct PanoPose {
  Eigen::Quaterniond enu_from_pano = Eigen::Quaterniond::Identity();
  Eigen::Vector3d center_enu = Eigen::Vector3d::Zero();
};

// Two unit vectors orthogonal to the unit vector `bearing` and to each other.
Eigen::Matrix<double, 3, 2> TangentBasis(const Eigen::Vector3d& bearing);

}  // namespace gsvloc

#endif  // GSVLOC_GEOMETRY_H_
