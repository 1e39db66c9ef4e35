// Guards that pybind11 leaves to its users, set on every class of the module.
//
// 1. Instances made by `Cls.__new__(Cls)` without a constructor. pybind11 (up
//    to 3.1 at least) hands such an instance to a bound function as if it held
//    a C++ value: its loader allocates raw storage the first time and treats
//    it as an object, so a member reads garbage and a method that touches a
//    std::vector crashes. pickle needs `__new__` (it creates the instance, then
//    calls `__setstate__`), so `__new__` stays; instead the loader's allocation
//    hook, which pybind11 calls only for an instance whose value was never
//    constructed, raises TypeError naming the class. `__init__` and
//    `__setstate__` still construct such an instance.
// 2. Pickle protocols 0 and 1 (and a bare `__reduce__()`): Python's fallback
//    builds a `pybind11_object` base, which pybind11 cannot allocate, and the
//    process aborts. A class with `__setstate__` is pickled at protocol 2 or
//    above whatever protocol is asked for; a class without one cannot be
//    pickled or copied (TypeError), where before an unconstructed copy came out.
#include <pybind11/pybind11.h>

#include <array>
#include <cstddef>
#include <stdexcept>
#include <string>
#include <utility>

#include "bindings.h"

namespace gsvloc {
namespace bindings {
namespace {

namespace py = pybind11;

constexpr std::size_t kMaxClasses = 64;
std::array<std::string, kMaxClasses> class_names;

template <std::size_t I>
void* RefuseUnconstructed(std::size_t /*size*/) {
  throw py::type_error("gsvloc." + class_names[I] +
                       " was created by __new__ and never constructed: "
                       "call gsvloc." + class_names[I] + "(...)");
}

template <std::size_t... I>
constexpr std::array<void* (*)(std::size_t), kMaxClasses> MakeRefusers(
    std::index_sequence<I...>) {
  return {&RefuseUnconstructed<I>...};
}

void GuardPickling(py::object cls, const std::string& name) {
  if (py::hasattr(cls, "__setstate__")) {
    // What object.__reduce_ex__(2) gives, without its protocol-0 fallback.
    auto reduce = [](py::object self) -> py::object {
      return py::make_tuple(py::module_::import("copyreg").attr("__newobj__"),
                            py::make_tuple(py::type::of(self)),
                            self.attr("__getstate__")());
    };
    cls.attr("__reduce_ex__") = py::cpp_function(
        [reduce](py::object self, int /*protocol*/) { return reduce(self); },
        py::is_method(cls), py::arg("protocol"));
    cls.attr("__reduce__") = py::cpp_function(reduce, py::is_method(cls));
    return;
  }
  auto refuse = [name](py::object /*self*/) -> py::object {
    throw py::type_error("gsvloc." + name + " cannot be pickled or copied");
  };
  cls.attr("__reduce_ex__") = py::cpp_function(
      [refuse](py::object self, int /*protocol*/) { return refuse(self); },
      py::is_method(cls), py::arg("protocol"));
  cls.attr("__reduce__") = py::cpp_function(refuse, py::is_method(cls));
}

}  // namespace

void GuardBoundClasses(py::module_& m) {
  static constexpr auto refusers =
      MakeRefusers(std::make_index_sequence<kMaxClasses>());
  std::size_t next = 0;
  for (const auto item : m.attr("__dict__").cast<py::dict>()) {
    if (!PyType_Check(item.second.ptr())) continue;
    auto* type = reinterpret_cast<PyTypeObject*>(item.second.ptr());
    py::detail::type_info* info = py::detail::get_type_info(type);
    if (info == nullptr) continue;  // an exception type, not a bound class
    if (next == kMaxClasses) {
      throw std::logic_error("GuardBoundClasses: raise kMaxClasses");
    }
    class_names[next] = py::str(item.first).cast<std::string>();
    info->operator_new = refusers[next];
    GuardPickling(py::reinterpret_borrow<py::object>(item.second),
                  class_names[next]);
    ++next;
  }
}

}  // namespace bindings
}  // namespace gsvloc
