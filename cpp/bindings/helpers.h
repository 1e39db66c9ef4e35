// Conversion and checking helpers shared by the binding files: NumPy arrays
// to gsvloc views, vectors, rotations and options structs, and back; the
// error messages name the function, the argument, what was got and what was
// expected.
#ifndef GSVLOC_BINDINGS_HELPERS_H_
#define GSVLOC_BINDINGS_HELPERS_H_

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cstdint>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "gsvloc/image.h"

namespace gsvloc {
namespace bindings {

namespace py = pybind11;

// "(4, 4, 3)" (a 1-d array as "(4,)").
std::string ShapeString(const py::array& array);

// "float64 with shape (4, 4, 4, 2)".
std::string DescribeArray(const py::array& array);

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

// Throws std::invalid_argument "fn: name must be finite (got value)".
void CheckFinite(const char* fn, const char* name, double value);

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

template <typename Options>
void CheckOptions(const Options& options, const char* cls) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument(std::string(cls) + ": " + error);
}

// Sets fields of an options object from keyword arguments. An unknown key
// raises TypeError naming the class, the key and the closest field.
void ApplyKwargs(py::object self, const py::kwargs& kwargs, const char* cls);

// The fields of a bound options class (its properties), in the order they
// were bound.
py::list OptionFields(const py::handle& cls);

// {field: value} of an options object, and "Name(field=value, ...)".
py::dict OptionsDict(const py::object& self);
std::string OptionsRepr(const py::object& self);

// Binds an options struct as a Python class: built from keyword arguments,
// with check() (ValueError naming the field), to_dict(), value equality,
// repr and pickling (so copy.copy and copy.deepcopy work). The caller adds
// the fields with def_readwrite(name, member, doc).
template <typename Options>
py::class_<Options> BindOptions(py::module_& m, const char* name, const char* doc) {
  py::class_<Options> cls(m, name, doc);
  cls.def(py::init([name](const py::kwargs& kwargs) {
       Options options;
       ApplyKwargs(py::cast(&options, py::return_value_policy::reference), kwargs, name);
       return options;
     }))
      .def("check", [name](const Options& o) { CheckOptions(o, name); },
           "Raise ValueError naming the first invalid field.")
      .def("to_dict", [](const py::object& self) { return OptionsDict(self); },
           "The fields as a dict (JSON-ready); the class accepts it back as keyword arguments.")
      .def("__eq__", [](const py::object& self, const py::object& other) -> py::object {
        if (!py::isinstance<Options>(other)) return py::reinterpret_borrow<py::object>(Py_NotImplemented);
        return py::bool_(OptionsDict(self).equal(OptionsDict(other)));
      })
      .def("__repr__", [](const py::object& self) { return OptionsRepr(self); })
      .def(py::pickle([](const py::object& self) { return OptionsDict(self); },
                      [name](const py::dict& state) {
                        Options options;
                        ApplyKwargs(py::cast(&options, py::return_value_policy::reference),
                                    state.cast<py::kwargs>(), name);
                        return options;
                      }));
  return cls;
}


// A packed copy of a uint8 HxW or HxWxC image for the feature stages.
py::array_t<std::uint8_t, py::array::c_style> PackedImage(const py::object& obj, const char* fn,
                                                          const char* name);

// An ImageView of an image from PackedImage.
ImageView<std::uint8_t> PackedView(const py::array_t<std::uint8_t, py::array::c_style>& image);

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

// A (N,) bool array of `values`.
py::array_t<bool> BoolArray(const std::vector<bool>& values);

// A (N, 3) float64 array of `points`.
py::array_t<double> PointsArray(const std::vector<Eigen::Vector3d>& points);

// A (N, 3, 3) float64 array of `matrices`, rows first.
py::array_t<double> MatricesArray(const std::vector<Eigen::Matrix3d>& matrices);

// Rotation i of a (N, 3, 3) array (a (3, 3) array when i < 0); throws
// std::invalid_argument naming `what` unless it is a finite rotation matrix.
Eigen::Matrix3d RotationAt(const RowsArray& a, py::ssize_t i, const char* fn, const std::string& what);

// A rotation matrix from a (3, 3) float array.
Eigen::Matrix3d RotationFrom(const py::object& obj, const char* fn, const char* name);

// A 3-vector from a (3,) float array.
Eigen::Vector3d Vector3From(const py::object& obj, const char* fn, const char* name);

}  // namespace bindings
}  // namespace gsvloc

#endif  // GSVLOC_BINDINGS_HELPERS_H_
