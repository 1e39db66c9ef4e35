// Python bindings of gsvloc/backproject.h and the panorama geometry of
// gsvloc/geometry.h: backproject, enu_from_pano, enu_from_virtual_cam and the
// panorama pixel / direction maps.
#include "bindings.h"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cmath>
#include <cstdint>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "gsvloc/backproject.h"
#include "gsvloc/camera.h"
#include "gsvloc/geometry.h"

#include "helpers.h"

namespace gsvloc {
namespace bindings {
namespace {

template <typename T>
py::array Render(py::array pano, const Camera& camera,
                 const BackprojectOptions& options) {
  const bool strides_ok = [&] {
    for (py::ssize_t i = 0; i < pano.ndim(); ++i) {
      if (pano.strides(i) % static_cast<py::ssize_t>(sizeof(T)) != 0) {
        return false;
      }
    }
    // The base as well: a view at an odd byte offset has whole-element
    // strides but misaligned elements (undefined behaviour to load).
    return reinterpret_cast<std::uintptr_t>(pano.data()) % alignof(T) == 0;
  }();
  if (!strides_ok) {
    // Strides that are not a whole number of elements, or a misaligned base:
    // gather from a fresh (aligned, C-ordered) copy.
    pano = pano.attr("copy")().cast<py::array>();
  }
  std::vector<py::ssize_t> shape = {camera.height, camera.width};
  if (pano.ndim() == 3) shape.push_back(pano.shape(2));
  py::array_t<T> out(shape);
  const ImageView<T> view = ViewOf<T>(pano);
  T* out_data = out.mutable_data();
  {
    py::gil_scoped_release release;
    Backproject(view, camera, options, out_data);
  }
  return std::move(out);
}

py::array BackprojectPy(const py::object& pano_obj, const Camera& camera,
                        double heading_deg, double pitch_deg, double roll_deg,
                        double pano_heading_deg, int num_threads) {
  if (!py::isinstance<py::array>(pano_obj)) {
    throw std::invalid_argument(
        "backproject: pano must be a numpy.ndarray (got " +
        py::str(py::type::handle_of(pano_obj).attr("__name__"))
            .cast<std::string>() +
        ")");
  }
  py::array pano = py::reinterpret_borrow<py::array>(pano_obj);
  const bool is_u8 = pano.dtype().equal(py::dtype::of<std::uint8_t>());
  const bool is_f32 = pano.dtype().equal(py::dtype::of<float>());
  const bool ndim_ok = pano.ndim() == 2 ||
                       (pano.ndim() == 3 && (pano.shape(2) == 1 ||
                                             pano.shape(2) == 3 ||
                                             pano.shape(2) == 4));
  if (!(is_u8 || is_f32) || !ndim_ok) {
    throw std::invalid_argument(
        "backproject: pano must be HxW or HxWxC (C = 1, 3 or 4) uint8/float32 "
        "(got " + DescribeArray(pano) + ")");
  }
  if (pano.shape(0) == 0 || pano.shape(1) == 0) {
    throw std::invalid_argument(
        "backproject: pano must not be empty (got " + DescribeArray(pano) +
        ")");
  }
  if (pano.shape(0) > INT32_MAX || pano.shape(1) > INT32_MAX) {
    throw std::invalid_argument("backproject: pano is too large (got " +
                                DescribeArray(pano) + ")");
  }
  BackprojectOptions options;
  options.heading_deg = heading_deg;
  options.pitch_deg = pitch_deg;
  options.roll_deg = roll_deg;
  options.pano_heading_deg = pano_heading_deg;
  options.num_threads = num_threads;
  // Backproject() checks the options and the camera before it renders.
  return is_u8 ? Render<std::uint8_t>(pano, camera, options)
               : Render<float>(pano, camera, options);
}

void CheckPanoSize(const char* fn, int pano_width, int pano_height) {
  if (pano_width <= 0 || pano_height <= 0) {
    std::ostringstream msg;
    msg << fn << ": pano_width and pano_height must be positive (got "
        << pano_width << "x" << pano_height << ")";
    throw std::invalid_argument(msg.str());
  }
}

py::array PanoPixelFromEnuDirectionPy(const py::object& dirs_obj,
                                      int pano_width, int pano_height,
                                      double pano_heading_deg) {
  const char* fn = "pano_pixel_from_enu_direction";
  CheckPanoSize(fn, pano_width, pano_height);
  CheckFinite(fn, "pano_heading_deg", pano_heading_deg);
  return MapRows<3, 2>(
      fn, "dirs_enu", dirs_obj,
      [&](py::ssize_t i, const double* in, double* out) {
        const Eigen::Vector3d d(in[0], in[1], in[2]);
        if (!d.allFinite() || d.squaredNorm() == 0.0) {
          std::ostringstream msg;
          msg << fn << ": dirs_enu[" << i
              << "] must be finite and non-zero (got [" << d.transpose()
              << "])";
          throw std::invalid_argument(msg.str());
        }
        Eigen::Map<Eigen::Vector2d>{out} = PanoPixelFromEnuDirection(
            d, pano_width, pano_height, pano_heading_deg);
      });
}

py::array EnuDirectionFromPanoPixelPy(const py::object& uv_obj, int pano_width,
                                      int pano_height,
                                      double pano_heading_deg) {
  const char* fn = "enu_direction_from_pano_pixel";
  CheckPanoSize(fn, pano_width, pano_height);
  CheckFinite(fn, "pano_heading_deg", pano_heading_deg);
  return MapRows<2, 3>(
      fn, "uv", uv_obj, [&](py::ssize_t i, const double* in, double* out) {
        const Eigen::Vector2d uv(in[0], in[1]);
        if (!uv.allFinite()) {
          std::ostringstream msg;
          msg << fn << ": uv[" << i << "] must be finite (got ["
              << uv.transpose() << "])";
          throw std::invalid_argument(msg.str());
        }
        Eigen::Map<Eigen::Vector3d>{out} = EnuDirectionFromPanoPixel(
            uv, pano_width, pano_height, pano_heading_deg);
      });
}

py::array EnuFromVirtualCamPy(double heading_deg, double pitch_deg,
                              double roll_deg) {
  const char* fn = "enu_from_virtual_cam";
  CheckFinite(fn, "heading_deg", heading_deg);
  CheckFinite(fn, "pitch_deg", pitch_deg);
  CheckFinite(fn, "roll_deg", roll_deg);
  const Eigen::Matrix3d m = EnuFromVirtualCam(heading_deg, pitch_deg, roll_deg);
  py::array_t<double> out({py::ssize_t{3}, py::ssize_t{3}});
  auto o = out.mutable_unchecked<2>();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) o(r, c) = m(r, c);
  }
  return std::move(out);
}

}  // namespace

void BindBackproject(py::module_& m) {
  m.def("enu_from_pano", [](double heading_deg, double pitch_deg, double roll_deg) {
        CheckFinite("enu_from_pano", "heading_deg", heading_deg);
        CheckFinite("enu_from_pano", "pitch_deg", pitch_deg);
        CheckFinite("enu_from_pano", "roll_deg", roll_deg);
        return gsvloc::EnuFromPano(heading_deg, pitch_deg, roll_deg);
      }, py::arg("heading_deg"),
        py::arg("pitch_deg") = 0.0, py::arg("roll_deg") = 0.0, R"doc(
Rotation from a panorama's own frame (centre column north, row 0 zenith) to
ENU: enu_from_virtual_cam(h, p, r) @ enu_from_virtual_cam(0, 0, 0).T.
)doc");

  m.def("backproject", &BackprojectPy, py::arg("pano"),
        py::arg("camera"), py::arg("heading_deg"), py::arg("pitch_deg") = 0.0,
        py::arg("roll_deg") = 0.0, py::arg("pano_heading_deg") = 0.0,
        py::kw_only(), py::arg("num_threads") = 0, R"doc(
Render a rectilinear (gnomonic) view of an equirectangular panorama.

Convention:
    World is local ENU (x east, y north, z up); headings are degrees clockwise
    from true north. A direction with azimuth a and elevation e (deg, up
    positive) lands at panorama pixel
    u = wrap(a - pano_heading_deg) / 360 * W + W / 2 - 0.5,
    v = (90 - e) / 180 * H - 0.5, wrap() into [-180, 180), pixel centres at
    integers; row 0 is the zenith side. The camera ray
    ((x - cx) / fx, (y - cy) / fy, 1) is rotated by Rz(roll_deg), then mapped
    to ENU by the columns right = (cos h, -sin h, 0),
    down = -(right x forward), forward = (sin h cos p, cos h cos p, sin p).
    Sampling is bilinear, wraps across the seam and clamps to the edge rows.
    A panorama that is not 2:1 is accepted and sampled with the same formulas
    (its pixels are then not square in angle). Full details and a worked
    example: docs/conventions.md.

Args:
    pano: (H, W) or (H, W, C) array, C in {1, 3, 4}, uint8 or float32, any
        strides.
    camera: gsvloc.Camera of the output view.
    heading_deg: heading of the optical axis, degrees clockwise from north.
    pitch_deg: elevation of the optical axis, degrees, positive looks up.
    roll_deg: roll about the optical axis, degrees.
    pano_heading_deg: heading of the panorama's centre column, degrees.
    num_threads: worker threads; 0 uses OpenMP's default (OMP_NUM_THREADS).

Returns:
    (camera.height, camera.width) or (camera.height, camera.width, C) array
    of the panorama's dtype (uint8 is rounded to nearest). The GIL is released
    while rendering.

Raises:
    ValueError: on a wrong ndim, dtype or channel count, an empty panorama,
        a non-finite angle or an invalid camera.
)doc");

  m.def("enu_from_virtual_cam", &EnuFromVirtualCamPy,
        py::arg("heading_deg"), py::arg("pitch_deg") = 0.0,
        py::arg("roll_deg") = 0.0, R"doc(
Rotation mapping virtual-camera rays (OpenCV axes) to ENU, roll included.

Convention:
    Columns of enu_from_cam * Rz(roll)^T are right, down and forward as in
    backproject(); enu_from_cam @ ray_cam gives the ENU direction of a camera
    ray. Angles in degrees.

Returns:
    (3, 3) float64 rotation matrix enu_from_cam.
)doc");

  m.def("pano_pixel_from_enu_direction", &PanoPixelFromEnuDirectionPy,
        py::arg("dirs_enu"), py::arg("pano_width"), py::arg("pano_height"),
        py::arg("pano_heading_deg") = 0.0, R"doc(
Continuous panorama pixel coordinates of ENU directions.

Convention:
    The panorama convention of backproject(): u in [-0.5, W - 0.5),
    v in [-0.5, H - 0.5], pixel centres at integers. Directions need not be
    unit length.

Args:
    dirs_enu: (N, 3) or (3,) directions in ENU, finite and non-zero.
    pano_width, pano_height: panorama size W, H in pixels.
    pano_heading_deg: heading of the panorama's centre column, degrees.

Returns:
    (N, 2) or (2,) float64 array of (u, v).
)doc");

  m.def("enu_direction_from_pano_pixel", &EnuDirectionFromPanoPixelPy,
        py::arg("uv"), py::arg("pano_width"), py::arg("pano_height"),
        py::arg("pano_heading_deg") = 0.0, R"doc(
Unit ENU directions of continuous panorama pixel coordinates.

The inverse of pano_pixel_from_enu_direction().

Args:
    uv: (N, 2) or (2,) pixel coordinates (u, v).
    pano_width, pano_height: panorama size W, H in pixels.
    pano_heading_deg: heading of the panorama's centre column, degrees.

Returns:
    (N, 3) or (3,) float64 unit directions in ENU.
)doc");
}

}  // namespace bindings
}  // namespace gsvloc
