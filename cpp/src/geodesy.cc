// WGS-84 geodesy through GeographicLib's LocalCartesian and Geocentric.
#include "gsvloc/geodesy.h"

#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

#include <GeographicLib/Geocentric.hpp>

namespace gsvloc {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

bool Finite(const Geodetic& p) {
  return std::isfinite(p.lat_deg) && std::isfinite(p.lon_deg) && std::isfinite(p.alt_m);
}

}  // namespace

void CheckLatitude(const char* fn, double lat_deg) {
  if (std::isfinite(lat_deg) && std::abs(lat_deg) > 90.0) {
    std::ostringstream msg;
    msg << fn << ": latitude must be in [-90, 90] degrees (got " << lat_deg << ")";
    throw std::invalid_argument(msg.str());
  }
}

LocalFrame::LocalFrame(double lat_deg, double lon_deg, double alt_m) : origin_{lat_deg, lon_deg, alt_m} {
  if (!Finite(origin_)) {
    std::ostringstream msg;
    msg << "LocalFrame: origin must be finite (got " << lat_deg << ", " << lon_deg << ", " << alt_m << ")";
    throw std::invalid_argument(msg.str());
  }
  CheckLatitude("LocalFrame", lat_deg);
  frame_.Reset(lat_deg, lon_deg, alt_m);
}

Eigen::Vector3d LocalFrame::EnuFromGeodetic(const Geodetic& p) const {
  if (!Finite(p)) return Eigen::Vector3d::Constant(kNaN);
  CheckLatitude("LocalFrame", p.lat_deg);
  Eigen::Vector3d enu;
  frame_.Forward(p.lat_deg, p.lon_deg, p.alt_m, enu.x(), enu.y(), enu.z());
  return enu;
}

Geodetic LocalFrame::GeodeticFromEnu(const Eigen::Vector3d& enu) const {
  if (!enu.allFinite()) return {kNaN, kNaN, kNaN};
  Geodetic p;
  frame_.Reverse(enu.x(), enu.y(), enu.z(), p.lat_deg, p.lon_deg, p.alt_m);
  return p;
}

Eigen::Vector3d EcefFromGeodetic(const Geodetic& p) {
  if (!Finite(p)) return Eigen::Vector3d::Constant(kNaN);
  CheckLatitude("ecef_from_geodetic", p.lat_deg);
  Eigen::Vector3d ecef;
  GeographicLib::Geocentric::WGS84().Forward(p.lat_deg, p.lon_deg, p.alt_m, ecef.x(), ecef.y(), ecef.z());
  return ecef;
}

Geodetic GeodeticFromEcef(const Eigen::Vector3d& ecef) {
  if (!ecef.allFinite()) return {kNaN, kNaN, kNaN};
  Geodetic p;
  GeographicLib::Geocentric::WGS84().Reverse(ecef.x(), ecef.y(), ecef.z(), p.lat_deg, p.lon_deg, p.alt_m);
  return p;
}

}  // namespace gsvloc
