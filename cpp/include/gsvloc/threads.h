// Thread counts of the core's OpenMP stages.
#ifndef GSVLOC_THREADS_H_
#define GSVLOC_THREADS_H_

#include <omp.h>

#include <algorithm>

namespace gsvloc {

// The most threads an options struct may ask for; Check() rejects more.
constexpr int kMaxThreads = 256;

// The thread count to run with: `requested` if positive (capped at
// kMaxThreads), otherwise the OpenMP default (OMP_NUM_THREADS).
inline int ResolveThreads(int requested) {
  return requested > 0 ? std::min(requested, kMaxThreads) : std::max(1, omp_get_max_threads());
}

}  // namespace gsvloc

#endif  // GSVLOC_THREADS_H_
