// The residuals of the pose stage as Ceres cost functors (templated on the
// scalar, for ceres::AutoDiffCostFunction), public so that they can be tested
// and reused: the angular error of a point on a panorama's sphere, the
// phone's reprojection error, and the Gaussian priors of the local bundle.
//
// Convention: ENU world, metres. A panorama's pose is PanoPose (geometry.h);
// a bearing is a unit direction in the panorama's own frame. A panorama's
// correction delta = [delta_rot (3), delta_center (3)] maps its metadata pose
// to enu_from_pano = Exp(delta_rot) * enu_from_pano_meta and
// center = center_meta + delta_center (delta_rot an ENU rotation vector,
// radians). The phone pose is cam_from_enu as an Eigen quaternion
// (x, y, z, w in memory, Ceres' EigenQuaternionManifold) and its centre in
// ENU. Residuals are whitened: divided by their sigma.
#ifndef GSVLOC_COST_FUNCTIONS_H_
#define GSVLOC_COST_FUNCTIONS_H_

#include <cmath>

#include <ceres/rotation.h>
#include <Eigen/Core>
#include <Eigen/Geometry>

#include "gsvloc/camera.h"
#include "gsvloc/geometry.h"

namespace gsvloc {

// The angle between an observed bearing and the direction to a point, as a
// 2-vector in the tangent plane of the bearing: its norm is the angle in
// radians (up to pi, also for points behind the bearing) and its direction
// says which way the point is off. `tangent` holds two unit vectors that
// complete the bearing to an orthonormal basis (TangentBasis()).
template <typename T>
void AngularResidual(const Eigen::Matrix<T, 3, 1>& direction, const Eigen::Vector3d& bearing,
                     const Eigen::Matrix<double, 3, 2>& tangent, T* residual) {
  using std::atan2;
  using std::sqrt;
  const T along = direction.dot(bearing.cast<T>());
  const T e1 = direction.dot(tangent.col(0).cast<T>());
  const T e2 = direction.dot(tangent.col(1).cast<T>());
  const T across = sqrt(e1 * e1 + e2 * e2 + T(1e-300));
  const T angle = atan2(across, along);
  residual[0] = e1 * angle / across;
  residual[1] = e2 * angle / across;
}

// Phone observation: pinhole reprojection error, whitened by the pixel sigma.
// Parameters: cam_from_enu (4, Eigen quaternion), centre (3), point (3).
// Returns false for a point not in front of the camera (z <= 1e-6).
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
// is its metadata corrected by delta = [delta_rot, delta_center], whitened by
// the bearing sigma. Parameters: delta (6), point (3).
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

// Angular error (radians, not whitened) of a point seen along `bearing` from
// a panorama held at `pose`: PanoBearingCost with a zero correction and unit
// sigma. Parameters: point (3).
struct FixedPanoBearingCost {
  FixedPanoBearingCost(const PanoPose& pose, const Eigen::Vector3d& bearing) : cost(pose, bearing, 1.0) {}

  template <typename T>
  bool operator()(const T* point, T* residual) const {
    const T zero_delta[6] = {T(0.0), T(0.0), T(0.0), T(0.0), T(0.0), T(0.0)};
    return cost(zero_delta, point, residual);
  }

  const PanoBearingCost cost;
};

// Gaussian prior of a panorama on its metadata: delta / sigma, coordinate-wise
// (a weight of 0 disables a coordinate). Parameters: delta (6).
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
// Parameters: point (3).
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

// Gaussian prior on the phone's horizontal centre. Parameters: centre (3).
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

}  // namespace gsvloc

#endif  // GSVLOC_COST_FUNCTIONS_H_
