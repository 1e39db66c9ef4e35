// The only pybind11 code of gsvloc: builds the module gsvloc._core.
// No Ceres, OpenCV or FLANN type crosses this boundary: NumPy arrays and
// gsvloc types only. std::invalid_argument becomes ValueError; other core
// failures become gsvloc.GsvlocError.
//
// Each stage's bindings live in bind_<stage>.cc (see bindings.h); this file
// sets up logging and the exception translator, registers the stages in an
// order where every type is registered before a signature uses it, and adds
// build_info and __version__.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <glog/logging.h>

#include <cstdlib>
#include <stdexcept>

#include "bindings.h"
#include "gsvloc/build_info.h"
#include "gsvloc/interrupt.h"

namespace py = pybind11;

PYBIND11_MODULE(_core, m) {
  // Ceres reports recoverable solver events (a rejected LM step, a rank-
  // deficient covariance) as glog warnings; the results carry their own
  // statuses, so only errors reach stderr unless GLOG_minloglevel says else.
  // (The portable wheel's Ceres uses miniglog, built to log fatal errors only.)
#ifndef GSVLOC_CERES_MINIGLOG
  if (std::getenv("GLOG_minloglevel") == nullptr) FLAGS_minloglevel = google::GLOG_ERROR;
#endif
  m.doc() = "gsvloc native core (C++): back-projection and geometry.";

  static py::exception<std::runtime_error> gsvloc_error(m, "GsvlocError",
                                                        PyExc_RuntimeError);
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const gsvloc::Interrupted&) {
      // The check below already raised the signal's exception (KeyboardInterrupt).
      if (PyErr_Occurred() == nullptr) PyErr_SetNone(PyExc_KeyboardInterrupt);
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

  // Long native loops poll this: Python runs its signal handlers (Ctrl-C
  // raises KeyboardInterrupt there) and the loop stops.
  gsvloc::SetInterruptCheck([]() {
    py::gil_scoped_acquire gil;
    return PyErr_CheckSignals() != 0;
  });

  // Registration order matters where a signature names another binding's
  // type (Camera before backproject, Features before kvld_filter, ...).
  gsvloc::bindings::BindGeodesy(m);
  gsvloc::bindings::BindCamera(m);
  gsvloc::bindings::BindRender(m);
  gsvloc::bindings::BindBackproject(m);
  gsvloc::bindings::BindFeatures(m);
  gsvloc::bindings::BindKvld(m);
  gsvloc::bindings::BindBundle(m);

  m.def("build_info", &gsvloc::BuildInfo, R"doc(
Versions of gsvloc and of the native libraries the core was built against.

Returns:
    dict with keys gsvloc, eigen, ceres, opencv (runtime), flann,
    geographiclib, openmp and compiler.
)doc");

  m.attr("__version__") = GSVLOC_VERSION;

  gsvloc::bindings::GuardBoundClasses(m);
}
