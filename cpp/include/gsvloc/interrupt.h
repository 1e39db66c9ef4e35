// Interrupting the core's long loops (Ctrl-C in Python).
//
// The core knows nothing of Python: its long loops (K-VLD's graph, RANSAC,
// Ceres solves) poll InterruptRequested(), and the bindings install a check
// that asks Python whether a signal is pending. A loop that sees a request
// stops and throws Interrupted, outside any OpenMP region.
#ifndef GSVLOC_INTERRUPT_H_
#define GSVLOC_INTERRUPT_H_

#include <stdexcept>

namespace gsvloc {

// Returns true when the work should stop. Called on the thread that called
// into the core, never inside an OpenMP parallel region.
using InterruptCheck = bool (*)();

// Installs `check` (nullptr: none, the default).
void SetInterruptCheck(InterruptCheck check);

// True when the installed check asks to stop. The check itself runs at most
// every 50 ms per thread; other calls cost a clock read. A request stays
// pending until ThrowIfInterrupted throws it. False inside an OpenMP
// parallel region (unless a request is pending).
bool InterruptRequested();

// Thrown by a loop that stopped on InterruptRequested().
class Interrupted : public std::runtime_error {
 public:
  explicit Interrupted(const std::string& what) : std::runtime_error(what) {}
};

// Throws Interrupted("<where>: interrupted") when InterruptRequested().
void ThrowIfInterrupted(const char* where);

}  // namespace gsvloc

#endif  // GSVLOC_INTERRUPT_H_
