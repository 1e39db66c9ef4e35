#include "gsvloc/interrupt.h"

#include <omp.h>

#include <atomic>
#include <chrono>
#include <string>

namespace gsvloc {
namespace {

std::atomic<InterruptCheck> installed{nullptr};
constexpr auto kPollInterval = std::chrono::milliseconds(50);

}  // namespace



void SetInterruptCheck(InterruptCheck check) { installed.store(check); }

// A request seen (by a Ceres callback, say) stays pending until
// ThrowIfInterrupted throws it: the check that reported it will not again.
thread_local bool pending = false;

bool InterruptRequested() {
  if (pending) return true;
  const InterruptCheck check = installed.load();
  if (check == nullptr || omp_in_parallel()) return false;
  thread_local auto last = std::chrono::steady_clock::time_point{};
  const auto now = std::chrono::steady_clock::now();
  if (now - last < kPollInterval) return false;
  last = now;
  pending = check();
  return pending;
}

void ThrowIfInterrupted(const char* where) {
  if (!InterruptRequested()) return;
  pending = false;
  throw Interrupted(std::string(where) + ": interrupted");
}

}  // namespace gsvloc
