// The registration functions of gsvloc._core, one per C++ stage. module.cc
// calls them in this order: a later stage's signatures name the types of an
// earlier one (Camera in backproject and LocalBundle, Features and Matches in
// kvld_filter), and pybind11 renders a type in a docstring by its Python name
// only once that type is registered.
#ifndef GSVLOC_BINDINGS_BINDINGS_H_
#define GSVLOC_BINDINGS_BINDINGS_H_

#include <pybind11/pybind11.h>

namespace gsvloc {
namespace bindings {

void BindGeodesy(pybind11::module_& m);      // bind_geodesy.cc: WGS-84 <-> ENU, ECEF.
void BindCamera(pybind11::module_& m);       // bind_camera.cc: Camera.
void BindRender(pybind11::module_& m);       // bind_render.cc: Scene.
void BindBackproject(pybind11::module_& m);  // bind_backproject.cc: backproject, panorama geometry.
void BindFeatures(pybind11::module_& m);     // bind_features.cc: Features, Matches, SIFT, matching.
void BindKvld(pybind11::module_& m);         // bind_kvld.cc: K-VLD.
void BindBundle(pybind11::module_& m);       // bind_bundle.cc: triangulation, PnP, local bundle.

// class_guards.cc: every class bound in `m` refuses, with TypeError, an
// instance made by __new__ whose constructor never ran, and pickles safely
// at any protocol (or refuses to). Call it last.
void GuardBoundClasses(pybind11::module_& m);

}  // namespace bindings
}  // namespace gsvloc

#endif  // GSVLOC_BINDINGS_BINDINGS_H_
