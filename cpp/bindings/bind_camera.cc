// Python bindings of gsvloc/camera.h: gsvloc.Camera.
#include "bindings.h"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cstdint>
#include <sstream>
#include <stdexcept>
#include <string>

#include "gsvloc/camera.h"

#include "helpers.h"

namespace gsvloc {
namespace bindings {
namespace {

Camera MakeCamera(double fx, double fy, double cx, double cy, std::int64_t width,
                  std::int64_t height) {
  if (width > kMaxSidePx || height > kMaxSidePx || width < INT32_MIN || height < INT32_MIN) {
    std::ostringstream msg;
    msg << "Camera: width and height must be in [1, " << kMaxSidePx << "] (got " << width << "x" << height << ")";
    throw std::invalid_argument(msg.str());
  }
  Camera camera;
  camera.fx = fx;
  camera.fy = fy;
  camera.cx = cx;
  camera.cy = cy;
  camera.width = static_cast<int>(width);
  camera.height = static_cast<int>(height);
  std::string error;
  if (!camera.Check(&error)) throw std::invalid_argument("Camera: " + error);
  return camera;
}

std::string CameraRepr(const Camera& c) {
  std::ostringstream out;
  out.precision(17);
  out << "Camera(fx=" << c.fx << ", fy=" << c.fy << ", cx=" << c.cx
      << ", cy=" << c.cy << ", width=" << c.width << ", height=" << c.height
      << ")";
  return out.str();
}

}  // namespace

void BindCamera(py::module_& m) {
  py::class_<Camera>(m, "Camera", R"doc(
Pinhole camera intrinsics (no distortion).

Convention:
    OpenCV pinhole: camera x right, y down, z forward. Pixel centres are at
    integer coordinates; pixel (x, y) has the ray
    ((x - cx) / fx, (y - cy) / fy, 1). fx, fy, cx, cy in pixels; width and
    height in pixels. Instances are immutable.

Args:
    fx, fy: focal lengths in pixels, > 0.
    cx, cy: principal point in pixels.
    width, height: image size in pixels, > 0.

Raises:
    ValueError: on a non-finite value, a non-positive focal length or size.
)doc")
      .def(py::init(&MakeCamera), py::arg("fx"), py::arg("fy"),
           py::arg("cx"), py::arg("cy"), py::arg("width"), py::arg("height"))
      .def_static("from_fov", [](double hfov_deg, std::int64_t width, std::int64_t height) {
        if (width > gsvloc::kMaxSidePx || height > gsvloc::kMaxSidePx || width < 1 || height < 1) {
          std::ostringstream msg;
          msg << "Camera.from_fov: width and height must be in [1, " << gsvloc::kMaxSidePx << "] (got " << width << "x"
              << height << ")";
          throw std::invalid_argument(msg.str());
        }
        return Camera::FromFov(hfov_deg, static_cast<int>(width), static_cast<int>(height));
      }, py::arg("hfov_deg"),
                  py::arg("width"), py::arg("height"), R"doc(
Camera with square pixels and the principal point at the image centre.

fx = fy = (width / 2) / tan(hfov_deg / 2), cx = (width - 1) / 2,
cy = (height - 1) / 2, so hfov_deg spans the outer pixel edges.

Args:
    hfov_deg: horizontal field of view in degrees, in (0, 180).
    width, height: image size in pixels, > 0.

Raises:
    ValueError: when hfov_deg or a size is out of range.
)doc")
      .def_readonly("fx", &Camera::fx, "Focal length along x, pixels.")
      .def_readonly("fy", &Camera::fy, "Focal length along y, pixels.")
      .def_readonly("cx", &Camera::cx, "Principal point x, pixels.")
      .def_readonly("cy", &Camera::cy, "Principal point y, pixels.")
      .def_readonly("width", &Camera::width, "Image width, pixels.")
      .def_readonly("height", &Camera::height, "Image height, pixels.")
      .def_property_readonly("hfov_deg", &Camera::HfovDeg,
                             "Horizontal field of view between the outer pixel "
                             "edges, degrees.")
      .def_property_readonly("vfov_deg", &Camera::VfovDeg,
                             "Vertical field of view between the outer pixel "
                             "edges, degrees.")
      .def_property_readonly(
          "K",
          [](const Camera& c) {
            py::array_t<double> k({py::ssize_t{3}, py::ssize_t{3}});
            auto o = k.mutable_unchecked<2>();
            const double values[3][3] = {
                {c.fx, 0.0, c.cx}, {0.0, c.fy, c.cy}, {0.0, 0.0, 1.0}};
            for (int r = 0; r < 3; ++r) {
              for (int col = 0; col < 3; ++col) o(r, col) = values[r][col];
            }
            return k;
          },
          "The 3x3 intrinsic matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] "
          "(float64).")
      .def("__repr__", &CameraRepr)
      .def("__eq__",
           [](const Camera& a, const Camera& b) {
             return a.fx == b.fx && a.fy == b.fy && a.cx == b.cx &&
                    a.cy == b.cy && a.width == b.width && a.height == b.height;
           },
           py::is_operator())
      .def("__hash__",
           [](const Camera& c) {
             return py::hash(py::make_tuple(c.fx, c.fy, c.cx, c.cy, c.width,
                                            c.height));
           })
      .def(py::pickle(
          [](const Camera& c) {
            return py::make_tuple(c.fx, c.fy, c.cx, c.cy, c.width, c.height);
          },
          [](const py::tuple& t) {
            if (t.size() != 6) {
              throw std::invalid_argument(
                  "Camera.__setstate__: state must be (fx, fy, cx, cy, width, height) (got " +
                  std::to_string(t.size()) + " values)");
            }
            static const char* const kFields[] = {"fx", "fy", "cx", "cy", "width", "height"};
            double values[6];
            for (int i = 0; i < 6; ++i) {
              const py::handle v = t[i];
              const bool integral = i >= 4;
              // A bool is an int to Python; neither it nor a str is a camera value.
              const bool number = !PyBool_Check(v.ptr()) &&
                                  (integral ? PyLong_Check(v.ptr()) != 0
                                            : (PyFloat_Check(v.ptr()) || PyLong_Check(v.ptr())));
              if (!number) {
                throw std::invalid_argument(
                    std::string("Camera.__setstate__: ") + kFields[i] + " must be " +
                    (integral ? "an int" : "a number") + " (got " +
                    py::str(py::type::handle_of(v).attr("__name__")).cast<std::string>() + ")");
              }
              values[i] = v.cast<double>();
            }
            return MakeCamera(values[0], values[1], values[2], values[3],
                              t[4].cast<std::int64_t>(), t[5].cast<std::int64_t>());
          }));
}

}  // namespace bindings
}  // namespace gsvloc
