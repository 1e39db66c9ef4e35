// A Ceres iteration callback that stops a solve on InterruptRequested();
// the caller then calls ThrowIfInterrupted after ceres::Solve returns.
#ifndef GSVLOC_SRC_CERES_INTERRUPT_H_
#define GSVLOC_SRC_CERES_INTERRUPT_H_

#include <ceres/iteration_callback.h>

#include "gsvloc/interrupt.h"

namespace gsvloc {
namespace internal {

class InterruptCallback : public ceres::IterationCallback {
 public:
  ceres::CallbackReturnType operator()(const ceres::IterationSummary&) override {
    return InterruptRequested() ? ceres::SOLVER_ABORT : ceres::SOLVER_CONTINUE;
  }
};

// One stateless instance for every solve.
inline ceres::IterationCallback* InterruptCallbackInstance() {
  static InterruptCallback callback;
  return &callback;
}

}  // namespace internal
}  // namespace gsvloc

#endif  // GSVLOC_SRC_CERES_INTERRUPT_H_
