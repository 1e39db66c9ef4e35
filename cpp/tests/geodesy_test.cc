#include "gsvloc/geodesy.h"

#include <cmath>
#include <stdexcept>

#include <gtest/gtest.h>

namespace gsvloc {
namespace {

TEST(Geodesy, TheOriginIsZeroAndNearbyPointsMatchTheMeridianArc) {
  const LocalFrame frame(0.0, 10.0, 0.0);
  EXPECT_LT(frame.EnuFromGeodetic({0.0, 10.0, 0.0}).norm(), 1e-9);
  // 0.001 deg of latitude at the equator: the WGS-84 meridian arc is 110574.276 m per degree there, and
  // the tangent plane's north coordinate is shorter than the arc by about a part in 1e10 at 110 m.
  const Eigen::Vector3d north = frame.EnuFromGeodetic({0.001, 10.0, 0.0});
  EXPECT_NEAR(north.y(), 110.574, 1e-3);
  EXPECT_NEAR(north.x(), 0.0, 1e-9);
  EXPECT_LT(north.z(), 0.0);  // the ellipsoid falls away below the tangent plane
  EXPECT_NEAR(north.z(), -north.y() * north.y() / (2 * 6335439.0), 1e-5);  // meridian radius of curvature
  // 0.001 deg of longitude at the equator: a * pi / 180 / 1000 m east.
  EXPECT_NEAR(frame.EnuFromGeodetic({0.0, 10.001, 0.0}).x(), 6378137.0 * M_PI / 180.0 / 1000.0, 1e-3);
}

TEST(Geodesy, RoundTripsThroughEnuAndEcef) {
  const LocalFrame frame(50.1109, 8.6821, 112.0);  // Frankfurt
  for (const Geodetic p : {Geodetic{50.1112, 8.6830, 110.0}, Geodetic{50.0, 8.5, 0.0}, Geodetic{-33.9, 151.2, 40.0}}) {
    const Geodetic back = frame.GeodeticFromEnu(frame.EnuFromGeodetic(p));
    EXPECT_NEAR(back.lat_deg, p.lat_deg, 1e-11);
    EXPECT_NEAR(back.lon_deg, p.lon_deg, 1e-11);
    EXPECT_NEAR(back.alt_m, p.alt_m, 1e-6);
    const Geodetic from_ecef = GeodeticFromEcef(EcefFromGeodetic(p));
    EXPECT_NEAR(from_ecef.lat_deg, p.lat_deg, 1e-11);
    EXPECT_NEAR(from_ecef.alt_m, p.alt_m, 1e-6);
  }
  // ENU is ECEF rotated about the origin: distances agree.
  const Geodetic a{50.1112, 8.6830, 110.0}, b{50.1120, 8.6790, 95.0};
  EXPECT_NEAR((frame.EnuFromGeodetic(a) - frame.EnuFromGeodetic(b)).norm(),
              (EcefFromGeodetic(a) - EcefFromGeodetic(b)).norm(), 1e-6);
}

TEST(Geodesy, UnknownPositionsStayUnknownAndBadLatitudesAreErrors) {
  const LocalFrame frame(1.0, 2.0, 3.0);
  EXPECT_TRUE(frame.EnuFromGeodetic({NAN, 2.0, 0.0}).array().isNaN().all());
  EXPECT_TRUE(std::isnan(frame.GeodeticFromEnu(Eigen::Vector3d(0.0, NAN, 0.0)).lat_deg));
  EXPECT_TRUE(EcefFromGeodetic({1.0, 2.0, INFINITY}).array().isNaN().all());
  EXPECT_THROW(frame.EnuFromGeodetic({90.5, 2.0, 0.0}), std::invalid_argument);
  EXPECT_THROW(EcefFromGeodetic({-91.0, 2.0, 0.0}), std::invalid_argument);
  EXPECT_THROW(LocalFrame(NAN, 0.0, 0.0), std::invalid_argument);
  EXPECT_THROW(LocalFrame(95.0, 0.0, 0.0), std::invalid_argument);
}

}  // namespace
}  // namespace gsvloc
