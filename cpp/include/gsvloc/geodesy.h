// WGS-84 geodesy of the core, through GeographicLib (Karney): a local
// East-North-Up frame about a geodetic origin, and ECEF.
//
// Convention: geodetic points are (lat_deg, lon_deg, alt_m) on WGS-84, alt the
// ellipsoidal height in metres. ENU is x east, y north, z up, metres, about
// the frame's origin. ECEF is metres. A non-finite coordinate gives NaN
// results (an unknown position stays unknown); a finite latitude outside
// [-90, 90] is an error.
#ifndef GSVLOC_GEODESY_H_
#define GSVLOC_GEODESY_H_

#include <Eigen/Core>
#include <GeographicLib/LocalCartesian.hpp>

namespace gsvloc {

struct Geodetic {
  double lat_deg = 0.0;
  double lon_deg = 0.0;
  double alt_m = 0.0;
};

// Throws std::invalid_argument naming `fn` when a finite latitude lies
// outside [-90, 90].
void CheckLatitude(const char* fn, double lat_deg);

class LocalFrame {
 public:
  // Throws std::invalid_argument on a non-finite origin or a latitude
  // outside [-90, 90].
  LocalFrame(double lat_deg, double lon_deg, double alt_m);

  Eigen::Vector3d EnuFromGeodetic(const Geodetic& point) const;
  Geodetic GeodeticFromEnu(const Eigen::Vector3d& enu) const;
  const Geodetic& origin() const { return origin_; }

 private:
  Geodetic origin_;
  GeographicLib::LocalCartesian frame_;
};

Eigen::Vector3d EcefFromGeodetic(const Geodetic& point);
Geodetic GeodeticFromEcef(const Eigen::Vector3d& ecef);

}  // namespace gsvloc

#endif  // GSVLOC_GEODESY_H_
