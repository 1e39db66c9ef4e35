// Versions of gsvloc and of the native libraries its core was built against.
#ifndef GSVLOC_BUILD_INFO_H_
#define GSVLOC_BUILD_INFO_H_

#include <map>
#include <string>

namespace gsvloc {

// Keys: gsvloc, eigen, ceres, opencv (the runtime library's own version),
// flann, geographiclib, openmp (the _OPENMP date), compiler.
std::map<std::string, std::string> BuildInfo();

}  // namespace gsvloc

#endif  // GSVLOC_BUILD_INFO_H_
