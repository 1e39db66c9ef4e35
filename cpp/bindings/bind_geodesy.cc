// Python bindings of gsvloc/geodesy.h: WGS-84 <-> local ENU and ECEF
// (GeographicLib), vectorised over rows.
#include "bindings.h"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <stdexcept>
#include <string>

#include <Eigen/Core>

#include "gsvloc/geodesy.h"

#include "helpers.h"

namespace gsvloc {
namespace bindings {
namespace {

Geodetic GeodeticOf(const double* in) { return {in[0], in[1], in[2]}; }

void Write(const Eigen::Vector3d& v, double* out) {
  out[0] = v.x();
  out[1] = v.y();
  out[2] = v.z();
}

void Write(const Geodetic& p, double* out) {
  out[0] = p.lat_deg;
  out[1] = p.lon_deg;
  out[2] = p.alt_m;
}

LocalFrame FrameOf(const py::object& origin_obj, const char* fn) {
  const auto origin = RowsArray::ensure(origin_obj);
  if (!origin || origin.ndim() != 1 || origin.shape(0) != 3) {
    throw std::invalid_argument(std::string(fn) + ": origin must be (lat_deg, lon_deg, alt_m)");
  }
  return LocalFrame(origin.at(0), origin.at(1), origin.at(2));
}

}  // namespace

void BindGeodesy(py::module_& m) {
  m.def("enu_from_geodetic",
        [](const py::object& points, const py::object& origin) {
          const LocalFrame frame = FrameOf(origin, "enu_from_geodetic");
          return MapRows<3, 3>("enu_from_geodetic", "points", points, [&](py::ssize_t, const double* in, double* out) {
            Write(frame.EnuFromGeodetic(GeodeticOf(in)), out);
          });
        },
        py::arg("points"), py::arg("origin"), R"doc(
Local East-North-Up coordinates of WGS-84 points (GeographicLib's LocalCartesian).

Args:
    points: (N, 3) or (3,) rows of (lat_deg, lon_deg, alt_m), alt ellipsoidal.
    origin: (lat_deg, lon_deg, alt_m) of the frame's origin.

Returns:
    (N, 3) or (3,) ENU metres. A row with a non-finite value gives NaN; a
    latitude outside [-90, 90] raises ValueError.
)doc");

  m.def("geodetic_from_enu",
        [](const py::object& enu, const py::object& origin) {
          const LocalFrame frame = FrameOf(origin, "geodetic_from_enu");
          return MapRows<3, 3>("geodetic_from_enu", "enu", enu, [&](py::ssize_t, const double* in, double* out) {
            Write(frame.GeodeticFromEnu(Eigen::Vector3d(in[0], in[1], in[2])), out);
          });
        },
        py::arg("enu"), py::arg("origin"), R"doc(
WGS-84 (lat_deg, lon_deg, alt_m) rows of local ENU points: the inverse of
enu_from_geodetic.
)doc");

  m.def("ecef_from_geodetic",
        [](const py::object& points) {
          return MapRows<3, 3>("ecef_from_geodetic", "points", points, [](py::ssize_t, const double* in, double* out) {
            Write(EcefFromGeodetic(GeodeticOf(in)), out);
          });
        },
        py::arg("points"), R"doc(
Earth-centred, Earth-fixed metres of WGS-84 (lat_deg, lon_deg, alt_m) rows
(GeographicLib's Geocentric).
)doc");

  m.def("geodetic_from_ecef",
        [](const py::object& ecef) {
          return MapRows<3, 3>("geodetic_from_ecef", "ecef", ecef, [](py::ssize_t, const double* in, double* out) {
            Write(GeodeticFromEcef(Eigen::Vector3d(in[0], in[1], in[2])), out);
          });
        },
        py::arg("ecef"), R"doc(
WGS-84 (lat_deg, lon_deg, alt_m) rows of ECEF points: the inverse of
ecef_from_geodetic.
)doc");
}

}  // namespace bindings
}  // namespace gsvloc
