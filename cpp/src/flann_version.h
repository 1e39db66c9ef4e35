// The FLANN version features.cc is written for. Internal: not part of the
// public headers.
//
// features.cc specialises flann::KDTreeIndex<Distance>::buildIndexImpl(), a
// private member, with a body copied from FLANN 1.9 that uses that version's
// private fields, so that a seed gives the same forest. Another FLANN may
// build its trees differently: stop the build rather than produce a matcher
// that is silently no longer seeded. cmake/FlannVersion.cmake checks the same
// at configure time; keep the two in step.
#ifndef GSVLOC_SRC_FLANN_VERSION_H_
#define GSVLOC_SRC_FLANN_VERSION_H_

#include <flann/config.h>

static_assert(FLANN_VERSION_MAJOR_ == 1 && FLANN_VERSION_MINOR_ == 9,
              "gsvloc needs FLANN 1.9.x (cpp/src/features.cc specialises a private member of "
              "FLANN 1.9's KDTreeIndex to seed its forests); found FLANN " FLANN_VERSION_);

#endif  // GSVLOC_SRC_FLANN_VERSION_H_
