// Conversion and checking helpers shared by the binding files.
#include "helpers.h"

#include <sstream>
#include <stdexcept>
#include <string>

#include <Eigen/LU>  // Matrix::determinant

#include "gsvloc/camera.h"  // kMaxSidePx

namespace gsvloc {
namespace bindings {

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

void CheckFinite(const char* fn, const char* name, double value) {
  if (!std::isfinite(value)) {
    std::ostringstream msg;
    msg << fn << ": " << name << " must be finite (got " << value << ")";
    throw std::invalid_argument(msg.str());
  }
}

// Sets fields of an options object from keyword arguments. An unknown key
// raises TypeError naming the class, the key and the closest field.
py::list OptionFields(const py::handle& cls) {
  py::list fields;
  const py::handle property = reinterpret_cast<PyObject*>(&PyProperty_Type);
  for (const auto& item : cls.attr("__dict__").attr("items")()) {
    const auto pair = item.cast<py::tuple>();
    const std::string n = py::str(pair[0]);
    if (n.rfind("_", 0) != 0 && py::isinstance(pair[1], property)) fields.append(pair[0]);
  }
  return fields;
}

py::dict OptionsDict(const py::object& self) {
  py::dict out;
  for (const auto& name : OptionFields(py::type::handle_of(self))) out[name] = self.attr(name);
  return out;
}

std::string OptionsRepr(const py::object& self) {
  std::string out = py::str(py::type::handle_of(self).attr("__name__")).cast<std::string>() + "(";
  bool first = true;
  for (const auto& item : OptionsDict(self)) {
    if (!first) out += ", ";
    first = false;
    out += py::str(item.first).cast<std::string>() + "=" + py::repr(item.second).cast<std::string>();
  }
  return out + ")";
}

void ApplyKwargs(py::object self, const py::kwargs& kwargs, const char* cls) {
  const py::list fields = OptionFields(py::type::handle_of(self));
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

py::array_t<double> MatricesArray(const std::vector<Eigen::Matrix3d>& matrices) {
  py::array_t<double> out({static_cast<py::ssize_t>(matrices.size()), py::ssize_t{3}, py::ssize_t{3}});
  auto o = out.mutable_unchecked<3>();
  for (size_t i = 0; i < matrices.size(); ++i) {
    for (int a = 0; a < 3; ++a) {
      for (int b = 0; b < 3; ++b) o(static_cast<py::ssize_t>(i), a, b) = matrices[i](a, b);
    }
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

}  // namespace bindings
}  // namespace gsvloc
