// The only pybind11 code of gsvloc: builds the module gsvloc._core.
// No Ceres, OpenCV or FLANN type crosses this boundary: NumPy arrays and
// gsvloc types only. std::invalid_argument becomes ValueError; other core
// failures become gsvloc.GsvlocError.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <glog/logging.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <vector>
#include <sstream>
#include <stdexcept>
#include <string>

#include "gsvloc/backproject.h"
#include "gsvloc/build_info.h"
#include "gsvloc/bundle.h"
#include "gsvloc/camera.h"
#include "gsvloc/features.h"
#include "gsvloc/kvld.h"
#include "gsvloc/render.h"

namespace py = pybind11;

namespace gsvloc {
namespace {

std::string ShapeString(const py::array& array) {
  std::ostringstream out;
  out << "(";
  for (py::ssize_t i = 0; i < array.ndim(); ++i) {
    if (i > 0) out << ", ";
    out << array.shape(i);
  }
  if (array.ndim() == 1) out << ",";
  out << ")";
  return out.str();
}

std::string DescribeArray(const py::array& array) {
  return py::str(array.dtype()).cast<std::string>() + " with shape " +
         ShapeString(array);
}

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

template <typename T>
ImageView<T> ViewOf(const py::array& array) {
  ImageView<T> view;
  view.data = static_cast<const T*>(array.data());
  view.height = static_cast<int>(array.shape(0));
  view.width = static_cast<int>(array.shape(1));
  view.channels = array.ndim() == 3 ? static_cast<int>(array.shape(2)) : 1;
  const auto item = static_cast<py::ssize_t>(sizeof(T));
  view.row_stride = array.strides(0) / item;
  view.col_stride = array.strides(1) / item;
  view.channel_stride = array.ndim() == 3 ? array.strides(2) / item : 1;
  return view;
}

template <typename T>
py::array Render(py::array pano, const Camera& camera,
                 const BackprojectOptions& options) {
  const bool strides_ok = [&] {
    for (py::ssize_t i = 0; i < pano.ndim(); ++i) {
      if (pano.strides(i) % static_cast<py::ssize_t>(sizeof(T)) != 0) {
        return false;
      }
    }
    return true;
  }();
  if (!strides_ok) {
    // Strides that are not a whole number of elements: gather from a copy.
    pano = py::array_t<T, py::array::c_style | py::array::forcecast>::ensure(
        pano);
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

void CheckFinite(const char* fn, const char* name, double value) {
  if (!std::isfinite(value)) {
    std::ostringstream msg;
    msg << fn << ": " << name << " must be finite (got " << value << ")";
    throw std::invalid_argument(msg.str());
  }
}

using RowsArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

// Applies `map` to each row of `obj`, an (N, kIn) or (kIn,) float array, and
// returns (N, kOut) or (kOut,) float64. `map(i, in, out)` reads kIn values
// and writes kOut; it throws std::invalid_argument for a bad row.
template <int kIn, int kOut, typename Map>
py::array MapRows(const char* fn, const char* name, const py::object& obj,
                  Map&& map) {
  const RowsArray in = RowsArray::ensure(obj);
  if (!in) {
    throw std::invalid_argument(std::string(fn) + ": " + name +
                                " must be convertible to a float array");
  }
  const bool single = in.ndim() == 1 && in.shape(0) == kIn;
  if (!single && !(in.ndim() == 2 && in.shape(1) == kIn)) {
    std::ostringstream msg;
    msg << fn << ": " << name << " must have shape (N, " << kIn << ") or ("
        << kIn << ",) (got shape " << ShapeString(in) << ")";
    throw std::invalid_argument(msg.str());
  }
  const py::ssize_t n = single ? 1 : in.shape(0);
  py::array_t<double> out({n, py::ssize_t{kOut}});
  const double* src = in.data();
  double* dst = out.mutable_data();
  for (py::ssize_t i = 0; i < n; ++i) {
    map(i, src + kIn * i, dst + kOut * i);
  }
  if (single) return out.reshape({py::ssize_t{kOut}});
  return std::move(out);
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

// A 3-channel uint8 image view of `image` for Scene.add_texture.
ImageView<std::uint8_t> TextureView(const py::array& image) {
  if (!image.dtype().equal(py::dtype::of<std::uint8_t>()) || image.ndim() != 3 ||
      image.shape(2) != 3 || image.shape(0) == 0 || image.shape(1) == 0 ||
      image.shape(0) > kMaxSidePx || image.shape(1) > kMaxSidePx) {
    throw std::invalid_argument(
        "Scene.add_texture: image must be a non-empty HxWx3 uint8 array, sides at most 65536 (got " +
        DescribeArray(image) + ")");
  }
  return ViewOf<std::uint8_t>(image);
}

// Renders with the GIL released into a new HxWx3 image and, when asked, an
// HxW float32 depth map; returns the image or (image, depth).
template <typename RenderFn>
py::object RenderImage(int width, int height, bool with_depth,
                       RenderFn&& render) {
  py::array_t<std::uint8_t> image(
      {py::ssize_t{height}, py::ssize_t{width}, py::ssize_t{3}});
  py::array_t<float> depth;
  if (with_depth) depth = py::array_t<float>({py::ssize_t{height}, py::ssize_t{width}});
  std::uint8_t* image_data = image.mutable_data();
  float* depth_data = with_depth ? depth.mutable_data() : nullptr;
  {
    py::gil_scoped_release release;
    render(image_data, depth_data);
  }
  if (with_depth) return py::make_tuple(image, depth);
  return std::move(image);
}

// Sets fields of an options object from keyword arguments. An unknown key
// raises TypeError naming the class, the key and the closest field.
void ApplyKwargs(py::object self, const py::kwargs& kwargs, const char* cls) {
  py::list fields;
  for (const auto& name : py::module_::import("builtins").attr("dir")(self.attr("__class__"))) {
    const std::string n = py::str(name);
    if (n.rfind("_", 0) != 0 && n != "check") fields.append(name);
  }
  for (const auto& item : kwargs) {
    const std::string key = py::str(item.first);
    if (!fields.contains(item.first)) {
      py::list close = py::module_::import("difflib").attr("get_close_matches")(key, fields, 1, 0.0);
      std::string msg = std::string(cls) + ": unknown option '" + key + "'";
      if (!close.empty()) msg += "; the closest field is '" + py::str(close[0]).cast<std::string>() + "'";
      throw py::type_error(msg);
    }
    self.attr(item.first) = item.second;
  }
}

template <typename Options>
void CheckOptions(const Options& options, const char* cls) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument(std::string(cls) + ": " + error);
}

// A packed copy of a uint8 HxW or HxWxC image for the feature stages.
py::array_t<std::uint8_t, py::array::c_style> PackedImage(const py::object& obj, const char* fn,
                                                          const char* name) {
  if (!py::isinstance<py::array>(obj)) {
    throw std::invalid_argument(std::string(fn) + ": " + name + " must be a numpy.ndarray");
  }
  const py::array image = py::reinterpret_borrow<py::array>(obj);
  const bool ok = image.dtype().equal(py::dtype::of<std::uint8_t>()) &&
                  (image.ndim() == 2 || (image.ndim() == 3 && (image.shape(2) == 1 || image.shape(2) == 3 ||
                                                               image.shape(2) == 4)));
  if (!ok || image.size() == 0 || image.shape(0) > kMaxSidePx || image.shape(1) > kMaxSidePx) {
    throw std::invalid_argument(std::string(fn) + ": " + name +
                                " must be a non-empty HxW or HxWxC (C = 1, 3 or 4) uint8 image with sides of at "
                                "most 65536 (got " + DescribeArray(image) + ")");
  }
  return py::array_t<std::uint8_t, py::array::c_style>::ensure(image);
}

ImageView<std::uint8_t> PackedView(const py::array_t<std::uint8_t, py::array::c_style>& image) {
  return ImageView<std::uint8_t>::Packed(image.data(), static_cast<int>(image.shape(0)),
                                         static_cast<int>(image.shape(1)),
                                         image.ndim() == 3 ? static_cast<int>(image.shape(2)) : 1);
}

template <typename T>
py::array_t<T> ArrayOf(const std::vector<T>& values, std::vector<py::ssize_t> shape) {
  py::array_t<T> out(shape);
  std::copy(values.begin(), values.end(), out.mutable_data());
  return out;
}

// The values of an array of shape (rows,) (cols == 0) or (rows, cols).
template <typename T>
std::vector<T> VectorOf(const py::object& obj, const char* owner, const char* name, py::ssize_t rows,
                        py::ssize_t cols, const char* rows_from) {
  const auto array = py::array_t<T, py::array::c_style | py::array::forcecast>::ensure(obj);
  const bool ok = array && ((cols == 0 && array.ndim() == 1 && array.shape(0) == rows) ||
                            (cols > 0 && array.ndim() == 2 && array.shape(0) == rows && array.shape(1) == cols));
  if (!ok) {
    std::ostringstream msg;
    msg << owner << ": " << name << " must have shape (" << rows
        << (cols > 0 ? ", " + std::to_string(cols) : ",") << "), N from " << rows_from << " (got "
        << (array ? "shape " + ShapeString(array) : std::string("a non-numeric value")) << ")";
    throw std::invalid_argument(msg.str());
  }
  return std::vector<T>(array.data(), array.data() + array.size());
}

std::string CameraRepr(const Camera& c) {
  std::ostringstream out;
  out.precision(17);
  out << "Camera(fx=" << c.fx << ", fy=" << c.fy << ", cx=" << c.cx
      << ", cy=" << c.cy << ", width=" << c.width << ", height=" << c.height
      << ")";
  return out.str();
}


// An options struct from None (defaults), an instance, or a dict of its
// fields (unknown keys raise TypeError naming the closest field).
template <typename Options>
Options OptionsFrom(const py::object& obj, const char* fn, const char* cls) {
  Options options;
  if (obj.is_none()) return options;
  if (py::isinstance<py::dict>(obj)) {
    ApplyKwargs(py::cast(&options, py::return_value_policy::reference), obj.cast<py::kwargs>(), cls);
  } else if (py::isinstance<Options>(obj)) {
    options = obj.cast<Options>();
  } else {
    throw py::type_error(std::string(fn) + ": options must be a " + cls + ", a dict or None (got " +
                         py::str(py::type::handle_of(obj).attr("__name__")).cast<std::string>() + ")");
  }
  return options;
}

py::array_t<bool> BoolArray(const std::vector<bool>& values) {
  py::array_t<bool> out(static_cast<py::ssize_t>(values.size()));
  std::copy(values.begin(), values.end(), out.mutable_data());
  return out;
}

py::array_t<double> PointsArray(const std::vector<Eigen::Vector3d>& points) {
  py::array_t<double> out({static_cast<py::ssize_t>(points.size()), py::ssize_t{3}});
  double* d = out.mutable_data();
  for (const auto& p : points) {
    std::copy(p.data(), p.data() + 3, d);
    d += 3;
  }
  return out;
}

// Rotation i of a (N, 3, 3) array (a (3, 3) array when i < 0); throws
// std::invalid_argument naming `what` unless it is a finite rotation matrix.
Eigen::Matrix3d RotationAt(const RowsArray& a, py::ssize_t i, const char* fn, const std::string& what) {
  Eigen::Matrix3d r;
  for (int row = 0; row < 3; ++row) {
    for (int col = 0; col < 3; ++col) r(row, col) = i < 0 ? a.at(row, col) : a.at(i, row, col);
  }
  if (!r.allFinite() || !(r.transpose() * r).isIdentity(1e-6) || r.determinant() < 0) {
    throw std::invalid_argument(std::string(fn) + ": " + what + " must be a rotation matrix");
  }
  return r;
}

Eigen::Matrix3d RotationFrom(const py::object& obj, const char* fn, const char* name) {
  const auto a = RowsArray::ensure(obj);
  if (!a || a.ndim() != 2 || a.shape(0) != 3 || a.shape(1) != 3) {
    throw std::invalid_argument(std::string(fn) + ": " + name + " must be a (3, 3) float array");
  }
  return RotationAt(a, -1, fn, name);
}

Eigen::Vector3d Vector3From(const py::object& obj, const char* fn, const char* name) {
  const auto a = RowsArray::ensure(obj);
  if (!a || a.ndim() != 1 || a.shape(0) != 3) {
    throw std::invalid_argument(std::string(fn) + ": " + name + " must be a (3,) float array");
  }
  return Eigen::Vector3d(a.at(0), a.at(1), a.at(2));
}

// BundleInput from the COO-style arrays of LocalBundle's constructor.
BundleInput BundleInputFrom(const Camera& camera, const py::object& centers_obj, const py::object& rotations_obj,
                            const py::object& pixels_obj, const py::object& obs_track_obj,
                            const py::object& obs_pano_obj, const py::object& obs_bearings_obj,
                            const py::object& prior_obj, double prior_sigma) {
  const char* fn = "LocalBundle";
  const auto centers = RowsArray::ensure(centers_obj);
  const auto rotations = RowsArray::ensure(rotations_obj);
  if (!centers || !rotations || centers.ndim() != 2 || centers.shape(1) != 3 || rotations.ndim() != 3 ||
      rotations.shape(0) != centers.shape(0) || rotations.shape(1) != 3 || rotations.shape(2) != 3) {
    throw std::invalid_argument(std::string(fn) +
                                ": pano_centers_enu (P, 3) and enu_from_pano (P, 3, 3) must be float arrays with the "
                                "same P");
  }
  BundleInput input;
  input.camera = camera;
  const py::ssize_t num_panos = centers.shape(0);
  input.panoramas.resize(num_panos);
  for (py::ssize_t i = 0; i < num_panos; ++i) {
    const Eigen::Matrix3d r = RotationAt(rotations, i, fn, "enu_from_pano[" + std::to_string(i) + "]");
    input.panoramas[i].enu_from_pano = Eigen::Quaterniond(r).normalized();
    input.panoramas[i].center_enu = Eigen::Vector3d(centers.at(i, 0), centers.at(i, 1), centers.at(i, 2));
  }
  const auto pixels = RowsArray::ensure(pixels_obj);
  if (!pixels || pixels.ndim() != 2 || pixels.shape(1) != 2) {
    throw std::invalid_argument(std::string(fn) + ": pixels must be an (M, 2) float array");
  }
  const py::ssize_t num_tracks = pixels.shape(0);
  const auto obs_bearings = RowsArray::ensure(obs_bearings_obj);
  if (!obs_bearings || obs_bearings.ndim() != 2 || obs_bearings.shape(1) != 3) {
    throw std::invalid_argument(std::string(fn) + ": obs_bearings must be a (K, 3) float array");
  }
  const py::ssize_t k = obs_bearings.shape(0);
  const auto obs_track = VectorOf<std::int64_t>(obs_track_obj, fn, "obs_track", k, 0, "obs_bearings");
  const auto obs_pano = VectorOf<std::int64_t>(obs_pano_obj, fn, "obs_pano", k, 0, "obs_bearings");
  input.tracks.resize(num_tracks);
  for (py::ssize_t t = 0; t < num_tracks; ++t) input.tracks[t].pixel = Eigen::Vector2d(pixels.at(t, 0), pixels.at(t, 1));
  for (py::ssize_t i = 0; i < k; ++i) {
    if (obs_track[i] < 0 || obs_track[i] >= num_tracks || obs_pano[i] < 0 || obs_pano[i] >= num_panos) {
      throw std::invalid_argument(std::string(fn) + ": observation " + std::to_string(i) +
                                  " names a track or panorama out of range");
    }
    BundleTrack& track = input.tracks[obs_track[i]];
    track.panoramas.push_back(static_cast<int>(obs_pano[i]));
    track.bearings.emplace_back(obs_bearings.at(i, 0), obs_bearings.at(i, 1), obs_bearings.at(i, 2));
  }
  input.prior_center_enu = Vector3From(prior_obj, fn, "prior_center_enu");
  input.prior_position_sigma_m = prior_sigma;
  input.Check(fn);
  return input;
}

}  // namespace
}  // namespace gsvloc

PYBIND11_MODULE(_core, m) {
  // Ceres reports recoverable solver events (a rejected LM step, a rank-
  // deficient covariance) as glog warnings; the results carry their own
  // statuses, so only errors reach stderr unless GLOG_minloglevel says else.
  if (std::getenv("GLOG_minloglevel") == nullptr) FLAGS_minloglevel = google::GLOG_ERROR;
  using gsvloc::Camera;
  m.doc() = "gsvloc native core (C++): back-projection and geometry.";

  static py::exception<std::runtime_error> gsvloc_error(m, "GsvlocError",
                                                        PyExc_RuntimeError);
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const std::invalid_argument& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    } catch (const py::builtin_exception&) {
      throw;  // TypeError and friends keep their Python type
    } catch (const std::bad_alloc&) {
      throw;
    } catch (const std::runtime_error& e) {
      py::set_error(gsvloc_error, e.what());
    } catch (const std::exception& e) {  // e.g. cv::Exception from OpenCV
      py::set_error(gsvloc_error, e.what());
    }
  });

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
      .def(py::init(&gsvloc::MakeCamera), py::arg("fx"), py::arg("fy"),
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
      .def("__repr__", &gsvloc::CameraRepr)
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
              throw std::invalid_argument("Camera: bad pickle state");
            }
            return gsvloc::MakeCamera(t[0].cast<double>(), t[1].cast<double>(),
                                      t[2].cast<double>(), t[3].cast<double>(),
                                      t[4].cast<std::int64_t>(), t[5].cast<std::int64_t>());
          }));

  py::class_<gsvloc::Scene>(m, "Scene", R"doc(
A textured planar scene rendered by ray casting (C++, OpenMP).

The simulator builds street scenes from rectangles (ground, road markings,
facades) and renders pinhole frames and equirectangular panoramas from the
same scene, so that both agree geometrically.

Convention:
    ENU world (x east, y north, z up), metres. A quad is the set
    origin + a * edge_u + b * edge_v, a, b in [0, 1], with orthogonal edges;
    its texture repeats repeat_u times along edge_u and repeat_v times along
    edge_v, texture column 0 at a = 0 and row 0 at b = 1 (edge_v pointing up
    shows an image upright). Images are HxWx3 uint8 in the textures' channel
    order. Depth maps are float32 distances along each pixel's ray (metres,
    inf for the sky). Pinhole rendering takes enu_from_cam in OpenCV camera
    axes; panoramas follow docs/conventions.md.
)doc")
      .def(py::init<>())
      .def("add_texture",
           [](gsvloc::Scene& scene, const py::array& image) {
             return scene.AddTexture(gsvloc::TextureView(image));
           },
           py::arg("image"),
           "Add an HxWx3 uint8 texture (copied, mipmapped); returns its index.")
      .def("add_quad",
           [](gsvloc::Scene& scene, const Eigen::Vector3d& origin,
              const Eigen::Vector3d& edge_u, const Eigen::Vector3d& edge_v,
              int texture, double repeat_u, double repeat_v, double shade) {
             gsvloc::Quad quad;
             quad.origin = origin;
             quad.edge_u = edge_u;
             quad.edge_v = edge_v;
             quad.texture = texture;
             quad.repeat_u = repeat_u;
             quad.repeat_v = repeat_v;
             quad.shade = shade;
             return scene.AddQuad(quad);
           },
           py::arg("origin"), py::arg("edge_u"), py::arg("edge_v"),
           py::arg("texture"), py::arg("repeat_u") = 1.0,
           py::arg("repeat_v") = 1.0, py::arg("shade") = 1.0,
           "Add a textured rectangle (ENU metres); returns its index.")
      .def("set_sky", &gsvloc::Scene::SetSky, py::arg("zenith"),
           py::arg("horizon"),
           "Sky colours (3 values in [0, 255], the textures' channel order).")
      .def_property_readonly("num_quads", &gsvloc::Scene::num_quads)
      .def_property_readonly("num_textures", &gsvloc::Scene::num_textures)
      .def("render_pinhole",
           [](const gsvloc::Scene& scene, const Camera& camera,
              const Eigen::Matrix3d& enu_from_cam,
              const Eigen::Vector3d& center_enu, bool depth, int num_threads) {
             gsvloc::RenderOptions options;
             options.num_threads = num_threads;
             return gsvloc::RenderImage(
                 camera.width, camera.height, depth,
                 [&](std::uint8_t* image, float* depth_m) {
                   scene.RenderPinhole(camera, enu_from_cam, center_enu,
                                       options, image, depth_m);
                 });
           },
           py::arg("camera"), py::arg("enu_from_cam"), py::arg("center_enu"),
           py::kw_only(), py::arg("depth") = false, py::arg("num_threads") = 0,
           R"doc(
Render a pinhole frame seen from center_enu with rotation enu_from_cam.

Returns:
    (H, W, 3) uint8 image, or (image, depth) with depth (H, W) float32 metres
    along each ray when depth=True. The GIL is released while rendering.
)doc")
      .def("render_panorama",
           [](const gsvloc::Scene& scene, int width, int height,
              const Eigen::Vector3d& center_enu, double heading_deg,
              double pitch_deg, double roll_deg, bool depth, int num_threads) {
             gsvloc::RenderOptions options;
             options.num_threads = num_threads;
             if (width <= 0 || height <= 0) {
               throw std::invalid_argument(
                   "Scene.render_panorama: width and height must be positive");
             }
             return gsvloc::RenderImage(
                 width, height, depth, [&](std::uint8_t* image, float* depth_m) {
                   scene.RenderPanorama(width, height, center_enu, heading_deg,
                                        pitch_deg, roll_deg, options, image,
                                        depth_m);
                 });
           },
           py::arg("width"), py::arg("height"), py::arg("center_enu"),
           py::arg("heading_deg") = 0.0, py::arg("pitch_deg") = 0.0,
           py::arg("roll_deg") = 0.0, py::kw_only(), py::arg("depth") = false,
           py::arg("num_threads") = 0, R"doc(
Render an equirectangular panorama seen from center_enu.

Its centre column looks along heading_deg; pitch_deg and roll_deg tilt the
sphere as enu_from_pano() says.

Returns:
    (height, width, 3) uint8 image, or (image, depth) when depth=True.
)doc")
      .def("intersect",
           [](const gsvloc::Scene& scene, const py::object& origins_obj,
              const py::object& dirs_obj) {
             const auto origins = gsvloc::RowsArray::ensure(origins_obj);
             const auto dirs = gsvloc::RowsArray::ensure(dirs_obj);
             if (!origins || !dirs || origins.ndim() != 2 || dirs.ndim() != 2 ||
                 origins.shape(1) != 3 || dirs.shape(1) != 3 ||
                 origins.shape(0) != dirs.shape(0)) {
               throw std::invalid_argument(
                   "Scene.intersect: origins and directions must be (N, 3) "
                   "float arrays of equal length");
             }
             const py::ssize_t n = origins.shape(0);
             py::array_t<double> distance(n);
             py::array_t<int> quad(n);
             for (py::ssize_t i = 0; i < n; ++i) {
               const gsvloc::RayHit hit = scene.Intersect(
                   Eigen::Map<const Eigen::Vector3d>(origins.data() + 3 * i),
                   Eigen::Map<const Eigen::Vector3d>(dirs.data() + 3 * i));
               distance.mutable_data()[i] = hit.distance_m;
               quad.mutable_data()[i] = hit.quad;
             }
             return py::make_tuple(distance, quad);
           },
           py::arg("origins"), py::arg("directions"), R"doc(
Cast rays; returns (distance_m (N,), quad (N,)), inf and -1 for the sky.
)doc");

  m.def("enu_from_pano", [](double heading_deg, double pitch_deg, double roll_deg) {
        gsvloc::CheckFinite("enu_from_pano", "heading_deg", heading_deg);
        gsvloc::CheckFinite("enu_from_pano", "pitch_deg", pitch_deg);
        gsvloc::CheckFinite("enu_from_pano", "roll_deg", roll_deg);
        return gsvloc::EnuFromPano(heading_deg, pitch_deg, roll_deg);
      }, py::arg("heading_deg"),
        py::arg("pitch_deg") = 0.0, py::arg("roll_deg") = 0.0, R"doc(
Rotation from a panorama's own frame (centre column north, row 0 zenith) to
ENU: enu_from_virtual_cam(h, p, r) @ enu_from_virtual_cam(0, 0, 0).T.
)doc");

  m.def("backproject", &gsvloc::BackprojectPy, py::arg("pano"),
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

  m.def("enu_from_virtual_cam", &gsvloc::EnuFromVirtualCamPy,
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

  m.def("pano_pixel_from_enu_direction", &gsvloc::PanoPixelFromEnuDirectionPy,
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

  m.def("enu_direction_from_pano_pixel", &gsvloc::EnuDirectionFromPanoPixelPy,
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

  py::class_<gsvloc::Features>(m, "Features", R"doc(
Keypoints and descriptors of one image.

Convention:
    xy: (N, 2) float32 OpenCV pixel coordinates (pixel centres at integers).
    scale: (N,) float32 SIFT scale in pixels (half of OpenCV's KeyPoint.size).
    orientation_rad: (N,) float32, OpenCV's KeyPoint.angle in radians (from
    the x axis towards y, clockwise on screen). response: (N,) float32.
    descriptors: (N, 128) float32. Arrays are copies.
)doc")
      .def(py::init([](const py::object& xy, const py::object& scale, const py::object& orientation_rad,
                       const py::object& response, const py::object& descriptors) {
             const py::ssize_t n = py::len(scale);
             gsvloc::Features f;
             f.xy = gsvloc::VectorOf<float>(xy, "Features", "xy", n, 2, "len(scale)");
             f.scale = gsvloc::VectorOf<float>(scale, "Features", "scale", n, 0, "len(scale)");
             f.orientation_rad =
                 gsvloc::VectorOf<float>(orientation_rad, "Features", "orientation_rad", n, 0, "len(scale)");
             f.response = gsvloc::VectorOf<float>(response, "Features", "response", n, 0, "len(scale)");
             f.descriptors = gsvloc::VectorOf<float>(descriptors, "Features", "descriptors", n, 128, "len(scale)");
             gsvloc::CheckOptions(f, "Features");
             return f;
           }),
           py::arg("xy"), py::arg("scale"), py::arg("orientation_rad"), py::arg("response"),
           py::arg("descriptors"), "Features from arrays (N taken from scale).")
      .def("__len__", &gsvloc::Features::size)
      .def_property_readonly("xy", [](const gsvloc::Features& f) {
        return gsvloc::ArrayOf(f.xy, {f.size(), 2});
      })
      .def_property_readonly("scale", [](const gsvloc::Features& f) { return gsvloc::ArrayOf(f.scale, {f.size()}); })
      .def_property_readonly("orientation_rad", [](const gsvloc::Features& f) {
        return gsvloc::ArrayOf(f.orientation_rad, {f.size()});
      })
      .def_property_readonly("response", [](const gsvloc::Features& f) {
        return gsvloc::ArrayOf(f.response, {f.size()});
      })
      .def_property_readonly("descriptors", [](const gsvloc::Features& f) {
        return gsvloc::ArrayOf(f.descriptors, {f.size(), 128});
      })
      .def("serialize", [](const gsvloc::Features& f) { return py::bytes(f.Serialize()); },
           "A byte string for the panorama store's feature cache (Features.deserialize reads it).")
      .def_static("deserialize", [](const py::bytes& data) {
        return gsvloc::Features::Deserialize(std::string(data));
      }, py::arg("data"))
      .def(py::pickle([](const gsvloc::Features& f) { return py::bytes(f.Serialize()); },
                      [](const py::bytes& data) { return gsvloc::Features::Deserialize(std::string(data)); }))
      .def("__repr__", [](const gsvloc::Features& f) {
        return "<gsvloc.Features with " + std::to_string(f.size()) + " keypoints>";
      });

  py::class_<gsvloc::Matches>(m, "Matches", R"doc(
Putative matches between two feature sets.

Convention:
    indices: (M, 2) int64, (index into features_a, index into features_b),
    sorted by the first column. distances: (M,) float32 L2 descriptor
    distances.
)doc")
      .def(py::init([](const py::object& indices_obj, const py::object& distances_obj) {
             const py::array raw = py::array::ensure(indices_obj);
             if (!raw || (raw.size() > 0 && raw.dtype().kind() != 'i' && raw.dtype().kind() != 'u')) {
               throw std::invalid_argument("Matches: indices must be an integer array of shape (M, 2)");
             }
             const auto idx = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>::ensure(raw);
             if (!idx || idx.ndim() != 2 || idx.shape(1) != 2) {
               throw std::invalid_argument("Matches: indices must have shape (M, 2) (got shape " +
                                           gsvloc::ShapeString(raw) + ")");
             }
             gsvloc::Matches matches;
             const auto dist =
                 gsvloc::VectorOf<float>(distances_obj, "Matches", "distances", idx.shape(0), 0, "len(indices)");
             for (py::ssize_t i = 0; i < idx.shape(0); ++i) {
               const std::int64_t ia = idx.at(i, 0), ib = idx.at(i, 1);
               if (ia < 0 || ib < 0 || ia > INT32_MAX || ib > INT32_MAX) {
                 std::ostringstream msg;
                 msg << "Matches: indices[" << i << "] = (" << ia << ", " << ib << ") must be in [0, 2**31)";
                 throw std::invalid_argument(msg.str());
               }
               matches.indices.emplace_back(static_cast<int>(ia), static_cast<int>(ib));
             }
             matches.distances = dist;
             return matches;
           }),
           py::arg("indices"), py::arg("distances"))
      .def("__len__", &gsvloc::Matches::size)
      .def_property_readonly("indices", [](const gsvloc::Matches& mm) {
        py::array_t<std::int64_t> out({static_cast<py::ssize_t>(mm.size()), py::ssize_t{2}});
        auto o = out.mutable_unchecked<2>();
        for (int i = 0; i < mm.size(); ++i) {
          o(i, 0) = mm.indices[i].first;
          o(i, 1) = mm.indices[i].second;
        }
        return out;
      })
      .def_property_readonly("distances", [](const gsvloc::Matches& mm) {
        return gsvloc::ArrayOf(mm.distances, {mm.size()});
      });

  m.def("extract_features",
        [](const py::object& image_obj, int max_features, int num_octave_layers, double contrast_threshold,
           double edge_threshold, double sigma, bool root_sift) {
          gsvloc::SiftOptions options;
          options.root_sift = root_sift;
          options.max_features = max_features;
          options.num_octave_layers = num_octave_layers;
          options.contrast_threshold = contrast_threshold;
          options.edge_threshold = edge_threshold;
          options.sigma = sigma;
          gsvloc::CheckOptions(options, "extract_features");
          const auto image = gsvloc::PackedImage(image_obj, "extract_features", "image");
          const auto view = gsvloc::PackedView(image);
          py::gil_scoped_release release;
          return gsvloc::ExtractFeatures(view, options);
        },
        py::arg("image"), py::kw_only(), py::arg("max_features") = 4000, py::arg("num_octave_layers") = 3,
        py::arg("contrast_threshold") = 0.04, py::arg("edge_threshold") = 10.0, py::arg("sigma") = 1.6,
        py::arg("root_sift") = false, R"doc(
SIFT keypoints and descriptors (OpenCV's SIFT, in C++).

Args:
    image: HxW or HxWxC (C = 1, 3 BGR, 4 BGRA) uint8 image.
    max_features: keep the strongest this many (by response); 0 keeps all.
    num_octave_layers, contrast_threshold, edge_threshold, sigma: SIFT
        parameters (Lowe's defaults).
    root_sift: RootSIFT descriptors (L1-normalised, square-rooted; unit
        L2 norm), which match more reliably under L2 (Arandjelovic and
        Zisserman, CVPR 2012).

Returns:
    gsvloc.Features, strongest first; deterministic.
)doc");

  m.def("match_features",
        [](const gsvloc::Features& a, const gsvloc::Features& b, double ratio, bool cross_check, int num_trees,
           int checks, int seed, int num_threads) {
          gsvloc::MatchOptions options;
          options.ratio = ratio;
          options.cross_check = cross_check;
          options.num_trees = num_trees;
          options.checks = checks;
          options.seed = seed;
          options.num_threads = num_threads;
          py::gil_scoped_release release;
          return gsvloc::MatchFeatures(a, b, options);
        },
        py::arg("features_a"), py::arg("features_b"), py::arg("ratio") = 0.8, py::kw_only(),
        py::arg("cross_check") = false, py::arg("num_trees") = 4, py::arg("checks") = 128, py::arg("seed") = 0,
        py::arg("num_threads") = 0, R"doc(
Nearest-neighbour matching with a FLANN kd-tree forest and Lowe's ratio test.

Args:
    features_a, features_b: gsvloc.Features.
    ratio: keep a match when its distance is below ratio times the second
        best's.
    cross_check: also require that the match is b's best in a.
    num_trees, checks: FLANN forest size and leaves visited per query.
    seed: seeds the forest's randomisation; results are deterministic for
        a seed.

Returns:
    gsvloc.Matches sorted by index into features_a.
)doc");

  py::class_<gsvloc::KvldPyramid, std::shared_ptr<gsvloc::KvldPyramid>>(m, "KvldPyramid", R"doc(
The gradient pyramid K-VLD samples, built once per image and reusable.

A panorama view matched against many frames builds its pyramid once.

Args:
    image: HxW or HxWxC (C = 1, 3 BGR, 4 BGRA) uint8 image; grey levels on
        the 0-255 scale.
)doc")
      .def(py::init([](const py::object& image_obj, int num_threads) {
             const auto image = gsvloc::PackedImage(image_obj, "KvldPyramid", "image");
             const auto view = gsvloc::PackedView(image);
             py::gil_scoped_release release;
             return std::make_shared<gsvloc::KvldPyramid>(view, num_threads);
           }),
           py::arg("image"), py::kw_only(), py::arg("num_threads") = 0)
      .def_property_readonly("width", &gsvloc::KvldPyramid::width)
      .def_property_readonly("height", &gsvloc::KvldPyramid::height)
      .def_property_readonly("num_levels", &gsvloc::KvldPyramid::num_levels)
      .def_property_readonly("memory_bytes", &gsvloc::KvldPyramid::memory_bytes);

  py::class_<gsvloc::KvldOptions>(m, "KvldOptions", R"doc(
K-VLD parameters, with the reference implementation's defaults.

Build from keyword arguments or a dict: KvldOptions(k=2) or
KvldOptions(**values). An unknown key raises TypeError naming the closest
field; check() raises ValueError on an invalid value.

Fields:
    inlier_rate: expected inlier rate; sets the neighbourhood range
        R = sqrt(3 W H / (pi * inlier_rate * min(num keypoints, num matches))).
    k: gvld-consistent neighbours a match needs.
    vld_threshold: VLD distance under which two matches are gvld-consistent.
    geometric_threshold: relative geometric error for consistency.
    min_dist_px: both keypoint distances of a neighbour exceed this, pixels.
    max_connection: neighbours kept per match.
    max_contrast: VLDs of higher contrast are rejected.
    rescore_fraction, rescore_mean: drop a match when fewer than this
        fraction of its neighbours are under the geometric threshold and
        their mean error exceeds rescore_mean.
    geometric_verification, unique_match: the reference's switches.
    count_all_neighbours: also count every consistent neighbour exactly
        (2-4x the VLD work; the kept set is the same).
    retry, max_retries: rerun with k = 2 and a halved rate while the kept
        fraction is under inlier_rate.
    num_threads: 0 uses OpenMP's default.
)doc")
      .def(py::init([](const py::kwargs& kwargs) {
             gsvloc::KvldOptions options;
             gsvloc::ApplyKwargs(py::cast(&options, py::return_value_policy::reference), kwargs, "KvldOptions");
             return options;
           }))
      .def_readwrite("inlier_rate", &gsvloc::KvldOptions::inlier_rate)
      .def_readwrite("k", &gsvloc::KvldOptions::k)
      .def_readwrite("vld_threshold", &gsvloc::KvldOptions::vld_threshold)
      .def_readwrite("geometric_threshold", &gsvloc::KvldOptions::geometric_threshold)
      .def_readwrite("min_dist_px", &gsvloc::KvldOptions::min_dist_px)
      .def_readwrite("max_connection", &gsvloc::KvldOptions::max_connection)
      .def_readwrite("max_contrast", &gsvloc::KvldOptions::max_contrast)
      .def_readwrite("rescore_fraction", &gsvloc::KvldOptions::rescore_fraction)
      .def_readwrite("rescore_mean", &gsvloc::KvldOptions::rescore_mean)
      .def_readwrite("geometric_verification", &gsvloc::KvldOptions::geometric_verification)
      .def_readwrite("unique_match", &gsvloc::KvldOptions::unique_match)
      .def_readwrite("retry", &gsvloc::KvldOptions::retry)
      .def_readwrite("max_retries", &gsvloc::KvldOptions::max_retries)
      .def_readwrite("count_all_neighbours", &gsvloc::KvldOptions::count_all_neighbours)
      .def_readwrite("num_threads", &gsvloc::KvldOptions::num_threads)
      .def("check", [](const gsvloc::KvldOptions& o) { gsvloc::CheckOptions(o, "KvldOptions"); },
           "Raise ValueError naming the first invalid field.");

  py::class_<gsvloc::KvldResult>(m, "KvldResult", R"doc(
What K-VLD kept.

Convention:
    kept: (M,) bool per input match. consistent_neighbours: (M,) int32, the
    final count of gvld-consistent neighbours. score: (M,) float64 per match
    (see the C++ header). passes, inlier_rate_used, k_used: the retries run.
    num_vlds: VLDs computed.
)doc")
      .def_property_readonly("kept", [](const gsvloc::KvldResult& r) {
        py::array_t<bool> out(static_cast<py::ssize_t>(r.kept.size()));
        std::transform(r.kept.begin(), r.kept.end(), out.mutable_data(), [](std::uint8_t v) { return v != 0; });
        return out;
      })
      .def_property_readonly("consistent_neighbours", [](const gsvloc::KvldResult& r) {
        return gsvloc::ArrayOf(r.consistent_neighbours, {static_cast<py::ssize_t>(r.consistent_neighbours.size())});
      })
      .def_property_readonly("score", [](const gsvloc::KvldResult& r) {
        return gsvloc::ArrayOf(r.score, {static_cast<py::ssize_t>(r.score.size())});
      })
      .def_readonly("passes", &gsvloc::KvldResult::passes)
      .def_readonly("inlier_rate_used", &gsvloc::KvldResult::inlier_rate_used)
      .def_readonly("k_used", &gsvloc::KvldResult::k_used)
      .def_readonly("num_vlds", &gsvloc::KvldResult::num_vlds)
      .def_property_readonly("num_kept", &gsvloc::KvldResult::num_kept);

  m.def("kvld_filter",
        [](const py::object& image_a, const py::object& image_b, const gsvloc::Features& a,
           const gsvloc::Features& b, const gsvloc::Matches& matches, const py::object& options_obj) {
          const auto pyramid = [](const py::object& image, const char* name) {
            if (py::isinstance<gsvloc::KvldPyramid>(image)) return image.cast<std::shared_ptr<gsvloc::KvldPyramid>>();
            const auto packed = gsvloc::PackedImage(image, "kvld_filter", name);
            const auto view = gsvloc::PackedView(packed);
            py::gil_scoped_release release;
            return std::make_shared<gsvloc::KvldPyramid>(view);
          };
          const auto options = gsvloc::OptionsFrom<gsvloc::KvldOptions>(options_obj, "kvld_filter", "KvldOptions");
          const auto pa = pyramid(image_a, "image_a");
          const auto pb = pyramid(image_b, "image_b");
          py::gil_scoped_release release;
          return gsvloc::KvldFilter(*pa, *pb, a, b, matches.indices, options);
        },
        py::arg("image_a"), py::arg("image_b"), py::arg("features_a"), py::arg("features_b"), py::arg("matches"),
        py::arg("options") = py::none(), R"doc(
K-VLD outlier rejection (Liu & Marlet, BMVC 2012) of putative matches.

Args:
    image_a, image_b: the two uint8 images (grey, BGR or BGRA), or their
        gsvloc.KvldPyramid built once for reuse.
    features_a, features_b: the gsvloc.Features the matches index.
    matches: gsvloc.Matches (e.g. from match_features).
    options: gsvloc.KvldOptions, a dict of its fields, or None for the
        reference defaults.

Returns:
    gsvloc.KvldResult; kept[i] says whether matches.indices[i] survives.
)doc");

  py::class_<gsvloc::Triangulation>(m, "Triangulation", R"doc(
A point triangulated from panoramas with fixed poses.

Convention:
    status: "ok", "too_few_rays", "low_parallax", "behind" or "not_converged";
    point_enu only means something when status is "ok". rms_angle_rad is the
    RMS angular error of the rays at the point; parallax_deg the largest
    angle between two rays.
)doc")
      .def_property_readonly("status", [](const gsvloc::Triangulation& t) { return gsvloc::ToString(t.status); })
      .def_readonly("point_enu", &gsvloc::Triangulation::point_enu)
      .def_readonly("rms_angle_rad", &gsvloc::Triangulation::rms_angle_rad)
      .def_readonly("parallax_deg", &gsvloc::Triangulation::parallax_deg);

  m.def("triangulate_from_panoramas",
        [](const py::object& centers_obj, const py::object& rotations_obj, const py::object& bearings_obj,
           double min_parallax_deg) {
          const char* fn = "triangulate_from_panoramas";
          const auto centers = gsvloc::RowsArray::ensure(centers_obj);
          const auto rotations = gsvloc::RowsArray::ensure(rotations_obj);
          const auto bearings = gsvloc::RowsArray::ensure(bearings_obj);
          if (!centers || !rotations || !bearings || centers.ndim() != 2 || centers.shape(1) != 3 ||
              rotations.ndim() != 3 || rotations.shape(1) != 3 || rotations.shape(2) != 3 ||
              bearings.ndim() != 2 || bearings.shape(1) != 3 || rotations.shape(0) != centers.shape(0) ||
              bearings.shape(0) != centers.shape(0)) {
            throw std::invalid_argument(std::string(fn) +
                                        ": centers_enu (N, 3), enu_from_pano (N, 3, 3) and bearings (N, 3) "
                                        "must be float arrays with the same N");
          }
          std::vector<gsvloc::PanoPose> poses(centers.shape(0));
          std::vector<Eigen::Vector3d> rays(centers.shape(0));
          for (py::ssize_t i = 0; i < centers.shape(0); ++i) {
            const Eigen::Matrix3d r =
                gsvloc::RotationAt(rotations, i, fn, "enu_from_pano[" + std::to_string(i) + "]");
            poses[i].enu_from_pano = Eigen::Quaterniond(r);
            poses[i].center_enu = Eigen::Vector3d(centers.at(i, 0), centers.at(i, 1), centers.at(i, 2));
            rays[i] = Eigen::Vector3d(bearings.at(i, 0), bearings.at(i, 1), bearings.at(i, 2));
          }
          gsvloc::TriangulationOptions options;
          options.min_parallax_deg = min_parallax_deg;
          return gsvloc::TriangulateFromPanoramas(poses, rays, options);
        },
        py::arg("centers_enu"), py::arg("enu_from_pano"), py::arg("bearings"), py::arg("min_parallax_deg") = 1.0,
        R"doc(
Triangulate one point seen by panoramas whose poses are fixed.

Minimises the angular error on the panoramas' spheres (Ceres), starting from
the rays' least-squares midpoint.

Args:
    centers_enu: (N, 3) panorama centres, ENU metres.
    enu_from_pano: (N, 3, 3) rotations from each panorama's own frame to ENU
        (gsvloc.enu_from_pano).
    bearings: (N, 3) unit directions in each panorama's own frame
        (enu_direction_from_pano_pixel(uv, W, H, 0)).
    min_parallax_deg: the largest angle between two rays must exceed this.

Returns:
    gsvloc.Triangulation; bad geometry is a status, never an exception.
)doc");

  py::class_<gsvloc::PnpResult>(m, "PnpResult", R"doc(
The phone camera's pose from 3D-2D correspondences.

Convention:
    status: "ok", "too_few_points", "degenerate" or "too_few_inliers".
    enu_from_cam: (3, 3) rotation, OpenCV camera axes to ENU; center_enu: the
    camera centre, metres; inliers: indices into the correspondences;
    rms_reprojection_px over the inliers after refinement.
)doc")
      .def_property_readonly("status", [](const gsvloc::PnpResult& r) { return gsvloc::ToString(r.status); })
      .def_readonly("enu_from_cam", &gsvloc::PnpResult::enu_from_cam)
      .def_readonly("center_enu", &gsvloc::PnpResult::center_enu)
      .def_property_readonly("inliers", [](const gsvloc::PnpResult& r) {
        return gsvloc::ArrayOf(r.inliers, {static_cast<py::ssize_t>(r.inliers.size())});
      })
      .def_readonly("rms_reprojection_px", &gsvloc::PnpResult::rms_reprojection_px);

  m.def("estimate_camera_pose",
        [](const py::object& points_obj, const py::object& pixels_obj, const Camera& camera,
           double ransac_threshold_px, double confidence, int max_iterations, int min_inliers) {
          const auto points = gsvloc::RowsArray::ensure(points_obj);
          const auto pixels = gsvloc::RowsArray::ensure(pixels_obj);
          if (!points || !pixels || points.ndim() != 2 || points.shape(1) != 3 || pixels.ndim() != 2 ||
              pixels.shape(1) != 2 || points.shape(0) != pixels.shape(0)) {
            throw std::invalid_argument(
                "estimate_camera_pose: points_enu (N, 3) and pixels (N, 2) must be float arrays with the same N");
          }
          std::vector<Eigen::Vector3d> p(points.shape(0));
          std::vector<Eigen::Vector2d> q(points.shape(0));
          for (py::ssize_t i = 0; i < points.shape(0); ++i) {
            p[i] = Eigen::Vector3d(points.at(i, 0), points.at(i, 1), points.at(i, 2));
            q[i] = Eigen::Vector2d(pixels.at(i, 0), pixels.at(i, 1));
          }
          gsvloc::PnpOptions options;
          options.ransac_threshold_px = ransac_threshold_px;
          options.confidence = confidence;
          options.max_iterations = max_iterations;
          options.min_inliers = min_inliers;
          py::gil_scoped_release release;
          return gsvloc::EstimateCameraPose(p, q, camera, options);
        },
        py::arg("points_enu"), py::arg("pixels"), py::arg("camera"), py::kw_only(),
        py::arg("ransac_threshold_px") = 4.0, py::arg("confidence") = 0.999, py::arg("max_iterations") = 1000,
        py::arg("min_inliers") = 6, R"doc(
The camera pose from 3D points (ENU) and their pixels: RANSAC (EPnP) and
Levenberg-Marquardt refinement on the inliers (OpenCV, in C++).

Returns:
    gsvloc.PnpResult; bad geometry is a status, never an exception.
)doc");

  py::class_<gsvloc::BundleOptions>(m, "BundleOptions", R"doc(
Options of the local bundle adjustment (gsvloc.LocalBundle).

Build from keyword arguments or a dict; an unknown key raises TypeError
naming the closest field; check() raises ValueError on an invalid value.

Fields (units in the names):
    position_bound_m, rotation_bound_deg: Ceres parameter bounds on each
        coordinate of a panorama's change from its metadata (ENU metres; ENU
        rotation-vector components, degrees).
    pano_position_sigma_m, pano_heading_sigma_deg: Gaussian prior of the
        panoramas on their metadata; 0 switches a prior off.
    pano_tilt_sigma_deg: prior on pitch and roll, used when a pano prior is on.
    pixel_sigma_px: sigma of a phone-frame observation.
    bearing_sigma_rad: sigma of a panorama observation (angle on the sphere);
        pixel_sigma_px / f of the virtual view weighs a pixel alike in both.
    tukey_c: Tukey biweight constant on the whitened residual norm (3).
    initial_scale, num_stages: graduated robustness; the Tukey constant
        shrinks geometrically from tukey_c * initial_scale to tukey_c.
    fix_panoramas: hold panoramas at their metadata (fixed-pose BA).
    fix_points: hold points at their initial values.
    linear_solver: "dense_schur", "sparse_schur", "iterative_schur",
        "dense_qr" or "sparse_normal_cholesky".
    max_iterations (per stage), num_threads, compute_covariance.
    min_inliers: fewer inlier tracks is a failure.
    min_depth_m: points nearer the initial phone pose are dropped.
    min_spread_ratio, max_position_sigma_m: degeneracy tests (inliers on a
        line; a centre sigma above this) that give status "degenerate".
    essential_threshold_px, essential_iterations, min_pair_matches, seed:
        the 8-point RANSAC of initialize().
)doc")
      .def(py::init([](const py::kwargs& kwargs) {
             gsvloc::BundleOptions options;
             gsvloc::ApplyKwargs(py::cast(&options, py::return_value_policy::reference), kwargs, "BundleOptions");
             return options;
           }))
      .def_readwrite("position_bound_m", &gsvloc::BundleOptions::position_bound_m)
      .def_readwrite("rotation_bound_deg", &gsvloc::BundleOptions::rotation_bound_deg)
      .def_readwrite("pano_position_sigma_m", &gsvloc::BundleOptions::pano_position_sigma_m)
      .def_readwrite("pano_heading_sigma_deg", &gsvloc::BundleOptions::pano_heading_sigma_deg)
      .def_readwrite("pano_tilt_sigma_deg", &gsvloc::BundleOptions::pano_tilt_sigma_deg)
      .def_readwrite("pixel_sigma_px", &gsvloc::BundleOptions::pixel_sigma_px)
      .def_readwrite("bearing_sigma_rad", &gsvloc::BundleOptions::bearing_sigma_rad)
      .def_readwrite("tukey_c", &gsvloc::BundleOptions::tukey_c)
      .def_readwrite("initial_scale", &gsvloc::BundleOptions::initial_scale)
      .def_readwrite("num_stages", &gsvloc::BundleOptions::num_stages)
      .def_readwrite("fix_panoramas", &gsvloc::BundleOptions::fix_panoramas)
      .def_readwrite("fix_points", &gsvloc::BundleOptions::fix_points)
      .def_property(
          "linear_solver", [](const gsvloc::BundleOptions& o) { return gsvloc::ToString(o.linear_solver); },
          [](gsvloc::BundleOptions& o, const std::string& name) {
            o.linear_solver = gsvloc::BundleLinearSolverFromString(name);
          })
      .def_readwrite("max_iterations", &gsvloc::BundleOptions::max_iterations)
      .def_readwrite("num_threads", &gsvloc::BundleOptions::num_threads)
      .def_readwrite("compute_covariance", &gsvloc::BundleOptions::compute_covariance)
      .def_readwrite("min_inliers", &gsvloc::BundleOptions::min_inliers)
      .def_readwrite("min_depth_m", &gsvloc::BundleOptions::min_depth_m)
      .def_readwrite("min_spread_ratio", &gsvloc::BundleOptions::min_spread_ratio)
      .def_readwrite("max_position_sigma_m", &gsvloc::BundleOptions::max_position_sigma_m)
      .def_readwrite("essential_threshold_px", &gsvloc::BundleOptions::essential_threshold_px)
      .def_readwrite("essential_iterations", &gsvloc::BundleOptions::essential_iterations)
      .def_readwrite("min_pair_matches", &gsvloc::BundleOptions::min_pair_matches)
      .def_readwrite("seed", &gsvloc::BundleOptions::seed)
      .def("check", [](const gsvloc::BundleOptions& o) { gsvloc::CheckOptions(o, "BundleOptions"); },
           "Raise ValueError naming the first invalid field.");

  py::class_<gsvloc::BundleInit>(m, "BundleInit", R"doc(
Initial phone pose and points of a local bundle (LocalBundle.initialize).

Convention:
    status: "ok", "too_few_tracks" or "initialization_failed".
    enu_from_cam (3, 3) (OpenCV camera axes) and center_enu (3,), metres.
    points_enu (M, 3) with valid (M,) bool per track; pair_inliers (P,) the
    essential-matrix inliers of each (frame, panorama) pair, 0 where it failed.
    reference_panorama: index of the panorama with the most tracks.
)doc")
      .def_property_readonly("status", [](const gsvloc::BundleInit& r) { return gsvloc::ToString(r.status); })
      .def_readonly("reference_panorama", &gsvloc::BundleInit::reference_panorama)
      .def_readonly("enu_from_cam", &gsvloc::BundleInit::enu_from_cam)
      .def_readonly("center_enu", &gsvloc::BundleInit::center_enu)
      .def_property_readonly("points_enu", [](const gsvloc::BundleInit& r) { return gsvloc::PointsArray(r.points_enu); })
      .def_property_readonly("valid", [](const gsvloc::BundleInit& r) { return gsvloc::BoolArray(r.valid); })
      .def_property_readonly("pair_inliers", [](const gsvloc::BundleInit& r) {
        return gsvloc::ArrayOf(r.pair_inliers, {static_cast<py::ssize_t>(r.pair_inliers.size())});
      })
      .def_property_readonly("num_observations_used", [](const gsvloc::BundleInit& r) {
        size_t n = 0;
        for (const auto& t : r.observation_used) n += std::count(t.begin(), t.end(), true);
        return n;
      });

  py::class_<gsvloc::BundleResult>(m, "BundleResult", R"doc(
The solved local bundle.

Convention:
    status: "ok", "too_few_tracks", "solver_failed", "too_few_inliers" or
    "degenerate"; the
    pose means something only when it is "ok". enu_from_cam (3, 3), center_enu
    (3,) ENU metres; center_covariance (3, 3) m^2 (NaN unless covariance_ok;
    conditional on the panoramas unless a pano prior is on).
    pano_centers_enu (P, 3), enu_from_pano (P, 3, 3): adjusted panoramas;
    pano_deltas (P, 6): [ENU rotation vector (rad), centre change (m)].
    points_enu (M, 3); used, inlier (M,) bool; pano_inliers (P,) int.
    rms_reprojection_px over the inlier tracks' phone observations;
    initial_cost, final_cost of the last stage (Ceres' 1/2 sum rho);
    iterations over all stages.
)doc")
      .def_property_readonly("status", [](const gsvloc::BundleResult& r) { return gsvloc::ToString(r.status); })
      .def_readonly("enu_from_cam", &gsvloc::BundleResult::enu_from_cam)
      .def_readonly("center_enu", &gsvloc::BundleResult::center_enu)
      .def_readonly("center_covariance", &gsvloc::BundleResult::center_covariance)
      .def_readonly("covariance_ok", &gsvloc::BundleResult::covariance_ok)
      .def_property_readonly("pano_centers_enu", [](const gsvloc::BundleResult& r) {
        std::vector<Eigen::Vector3d> c;
        for (const auto& p : r.panoramas) c.push_back(p.center_enu);
        return gsvloc::PointsArray(c);
      })
      .def_property_readonly("enu_from_pano", [](const gsvloc::BundleResult& r) {
        py::array_t<double> out({static_cast<py::ssize_t>(r.panoramas.size()), py::ssize_t{3}, py::ssize_t{3}});
        auto o = out.mutable_unchecked<3>();
        for (size_t i = 0; i < r.panoramas.size(); ++i) {
          const Eigen::Matrix3d m = r.panoramas[i].enu_from_pano.toRotationMatrix();
          for (int a = 0; a < 3; ++a) {
            for (int b = 0; b < 3; ++b) o(i, a, b) = m(a, b);
          }
        }
        return out;
      })
      .def_property_readonly("pano_deltas", [](const gsvloc::BundleResult& r) {
        py::array_t<double> out({static_cast<py::ssize_t>(r.pano_deltas.size()), py::ssize_t{6}});
        double* d = out.mutable_data();
        for (const auto& v : r.pano_deltas) {
          std::copy(v.data(), v.data() + 6, d);
          d += 6;
        }
        return out;
      })
      .def_property_readonly("points_enu", [](const gsvloc::BundleResult& r) { return gsvloc::PointsArray(r.points_enu); })
      .def_property_readonly("used", [](const gsvloc::BundleResult& r) { return gsvloc::BoolArray(r.used); })
      .def_property_readonly("inlier", [](const gsvloc::BundleResult& r) { return gsvloc::BoolArray(r.inlier); })
      .def_property_readonly("pano_inliers", [](const gsvloc::BundleResult& r) {
        return gsvloc::ArrayOf(r.pano_inliers, {static_cast<py::ssize_t>(r.pano_inliers.size())});
      })
      .def_readonly("num_inliers", &gsvloc::BundleResult::num_inliers)
      .def_readonly("rms_reprojection_px", &gsvloc::BundleResult::rms_reprojection_px)
      .def_readonly("initial_cost", &gsvloc::BundleResult::initial_cost)
      .def_readonly("final_cost", &gsvloc::BundleResult::final_cost)
      .def_readonly("iterations", &gsvloc::BundleResult::iterations);

  py::class_<gsvloc::BundleInput>(m, "LocalBundle", R"doc(
A phone frame's local bundle: its tracks and the panoramas that see them.

Args:
    camera: the phone camera (gsvloc.Camera).
    pano_centers_enu: (P, 3) panorama centres from the metadata, ENU metres.
    enu_from_pano: (P, 3, 3) panorama rotations from the metadata
        (gsvloc.enu_from_pano of heading, pitch, roll).
    pixels: (M, 2) phone-frame pixel of each track.
    obs_track, obs_pano: (K,) integer track and panorama of each panorama
        observation; obs_bearings: (K, 3) its unit direction in the
        panorama's own frame (enu_direction_from_pano_pixel(uv, W, H, 0)).
    prior_center_enu: (3,) the phone's prior centre (EKF or GPS), ENU metres;
        it sets each pair's scale in initialize().
    prior_position_sigma_m: > 0 adds a Gaussian prior on the phone's E, N.

Raises:
    ValueError on shapes, non-finite values, non-unit bearings, indices out
    of range or a panorama named twice by one track.

Convention:
    ENU metres about one origin for every input; OpenCV camera axes. See
    docs/conventions.md and gsvloc/bundle.h for the parameterisation,
    residual weighting and bounds.
)doc")
      .def(py::init(&gsvloc::BundleInputFrom), py::arg("camera"), py::arg("pano_centers_enu"),
           py::arg("enu_from_pano"), py::arg("pixels"), py::arg("obs_track"), py::arg("obs_pano"),
           py::arg("obs_bearings"), py::arg("prior_center_enu"), py::arg("prior_position_sigma_m") = 0.0)
      .def_property_readonly("num_panoramas", [](const gsvloc::BundleInput& b) { return b.panoramas.size(); })
      .def_property_readonly("num_tracks", [](const gsvloc::BundleInput& b) { return b.tracks.size(); })
      .def_property_readonly("num_observations", [](const gsvloc::BundleInput& b) {
        size_t n = 0;
        for (const auto& t : b.tracks) n += t.panoramas.size();
        return n;
      })
      .def(
          "initialize",
          [](const gsvloc::BundleInput& b, const py::object& options_obj) {
            const auto options =
                gsvloc::OptionsFrom<gsvloc::BundleOptions>(options_obj, "LocalBundle.initialize", "BundleOptions");
            py::gil_scoped_release release;
            return gsvloc::InitializeLocalBundle(b, options);
          },
          py::arg("options") = py::none(), R"doc(
Initial phone pose and points from 8-point essential matrices of each
(frame, panorama) pair, recoverPose and triangulation; each point keeps its
estimate with the median distance from the reference panorama.

Returns:
    gsvloc.BundleInit; failures are a status.
)doc")
      .def(
          "initialize_from_panoramas",
          [](const gsvloc::BundleInput& b, const py::object& options_obj) {
            const auto options = gsvloc::OptionsFrom<gsvloc::BundleOptions>(
                options_obj, "LocalBundle.initialize_from_panoramas", "BundleOptions");
            py::gil_scoped_release release;
            return gsvloc::InitializeFromPanoramas(b, options);
          },
          py::arg("options") = py::none(), R"doc(
The fixed-pose strategy's start: tracks seen by two or more panoramas
triangulated with the panoramas at their metadata, then PnP (RANSAC and
refinement). ``valid`` marks the PnP inliers.

Returns:
    gsvloc.BundleInit; "too_few_tracks" or "initialization_failed" on failure.
)doc")
      .def(
          "solve",
          [](const gsvloc::BundleInput& b, const py::object& enu_from_cam_obj, const py::object& center_obj,
             const py::object& points_obj, const py::object& valid_obj, const py::object& options_obj) {
            const char* fn = "LocalBundle.solve";
            const auto options = gsvloc::OptionsFrom<gsvloc::BundleOptions>(options_obj, fn, "BundleOptions");
            const Eigen::Matrix3d r = gsvloc::RotationFrom(enu_from_cam_obj, fn, "enu_from_cam");
            const Eigen::Vector3d c = gsvloc::Vector3From(center_obj, fn, "center_enu");
            const auto m = static_cast<py::ssize_t>(b.tracks.size());
            const auto flat = gsvloc::VectorOf<double>(points_obj, fn, "points_enu", m, 3, "pixels");
            std::vector<Eigen::Vector3d> points(m);
            for (py::ssize_t i = 0; i < m; ++i) points[i] = Eigen::Vector3d(flat[3 * i], flat[3 * i + 1], flat[3 * i + 2]);
            std::vector<bool> valid(m, true);
            if (!valid_obj.is_none()) {
              const auto v = gsvloc::VectorOf<std::uint8_t>(py::array_t<bool>::ensure(valid_obj), fn, "valid", m, 0,
                                                            "pixels");
              for (py::ssize_t i = 0; i < m; ++i) valid[i] = v[i] != 0;
            }
            py::gil_scoped_release release;
            return gsvloc::SolveLocalBundle(b, r, c, points, valid, options);
          },
          py::arg("enu_from_cam"), py::arg("center_enu"), py::arg("points_enu"), py::arg("valid") = py::none(),
          py::arg("options") = py::none(), R"doc(
Solve the local bundle (Ceres, Tukey loss, bounded panorama poses) from an
initial phone pose and one point per track.

Args:
    enu_from_cam: (3, 3) initial phone rotation; center_enu: (3,) centre.
    points_enu: (M, 3) initial points; valid: (M,) bool, the tracks to use
        (all when None).
    options: gsvloc.BundleOptions, a dict of its fields, or None.

Returns:
    gsvloc.BundleResult; bad geometry or a failed solve is a status.
)doc")
      .def(
          "solve_from",
          [](const gsvloc::BundleInput& b, const gsvloc::BundleInit& init, const py::object& options_obj) {
            const char* fn = "LocalBundle.solve_from";
            const auto options = gsvloc::OptionsFrom<gsvloc::BundleOptions>(options_obj, fn, "BundleOptions");
            if (init.points_enu.size() != b.tracks.size()) {
              throw std::invalid_argument(std::string(fn) + ": init belongs to another bundle");
            }
            py::gil_scoped_release release;
            return gsvloc::SolveLocalBundle(b, init.enu_from_cam, init.center_enu, init.points_enu, init.valid,
                                            options, init.observation_used);
          },
          py::arg("init"), py::arg("options") = py::none(), R"doc(
Solve from initialize()'s result, with only the panorama observations its
essential matrices agree with (the usual path).

Returns:
    gsvloc.BundleResult; bad geometry or a failed solve is a status.
)doc");

  m.def("build_info", &gsvloc::BuildInfo, R"doc(
Versions of gsvloc and of the native libraries the core was built against.

Returns:
    dict with keys gsvloc, eigen, ceres, opencv (runtime), flann,
    geographiclib, openmp and compiler.
)doc");

  m.attr("__version__") = GSVLOC_VERSION;
}
