// Links into the portable wheel's extension only (GSVLOC_PORTABLE).
//
// The static libstdc++ of GCC 12 on Debian 12 draws std::random_device's
// entropy from arc4random(), which glibc exports only since 2.36. That one
// symbol would raise the wheel's glibc floor from 2.35 to 2.36, so the link
// redirects it (-Wl,--wrap=arc4random) here, to getrandom() (glibc 2.25),
// the system call arc4random itself reads.
#include <sys/random.h>

#include <cerrno>
#include <cstdlib>

extern "C" unsigned int __wrap_arc4random(void) {
  unsigned int value = 0;
  for (;;) {
    const ssize_t got = getrandom(&value, sizeof(value), 0);
    if (got == static_cast<ssize_t>(sizeof(value))) return value;
    if (got < 0 && errno != EINTR) std::abort();  // no entropy source: arc4random aborts too
  }
}
