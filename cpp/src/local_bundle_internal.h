// Private to the local bundle's sources (local_bundle.cc, bundle_init.cc).
#ifndef GSVLOC_SRC_LOCAL_BUNDLE_INTERNAL_H_
#define GSVLOC_SRC_LOCAL_BUNDLE_INTERNAL_H_

#include "gsvloc/local_bundle.h"

namespace gsvloc {

// Throws std::invalid_argument "fn: <the first invalid field>" unless
// options.Check() holds.
void CheckBundleOptions(const BundleOptions& options, const char* fn);

}  // namespace gsvloc

#endif  // GSVLOC_SRC_LOCAL_BUNDLE_INTERNAL_H_
