// Branch-free float approximations shared by the vectorised kernels of the
// core (back-projection, K-VLD). Internal: not part of the public headers.
#ifndef GSVLOC_SRC_FAST_MATH_H_
#define GSVLOC_SRC_FAST_MATH_H_

#include <cmath>

namespace gsvloc {
namespace internal {

// atan(t) for t in [0, 1] as t * P(t^2): a degree-7 polynomial in t^2 fitted
// for minimal maximum error. In float arithmetic the error is below 1.5e-7 rad
// (1.6e-4 px on a 6656 px wide panorama); the unit tests hold it to that.
inline float AtanUnit(float t) {
  const float s = t * t;
  float p = -0.004054558929055929f;
  p = p * s + 0.021862929686903954f;
  p = p * s - 0.05591228976845741f;
  p = p * s + 0.09642194956541061f;
  p = p * s - 0.1390862911939621f;
  p = p * s + 0.19946566224098206f;
  p = p * s - 0.33329859375953674f;
  p = p * s + 0.9999993443489075f;
  return p * t;
}

// atan2(y, x) in (-pi, pi], 0 for (0, 0); selects instead of branches, so
// loops over it vectorise (with -fno-trapping-math).
inline float FastAtan2(float y, float x) {
  const float ax = std::fabs(x);
  const float ay = std::fabs(y);
  const float hi = ax > ay ? ax : ay;
  const float lo = ax > ay ? ay : ax;
  const float t = lo / (hi > 1e-30f ? hi : 1e-30f);
  float r = AtanUnit(t);
  r = ay > ax ? static_cast<float>(M_PI_2) - r : r;
  r = x < 0.0f ? static_cast<float>(M_PI) - r : r;
  return y < 0.0f ? -r : r;
}

}  // namespace internal
}  // namespace gsvloc

#endif  // GSVLOC_SRC_FAST_MATH_H_
