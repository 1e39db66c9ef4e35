#include "gsvloc/interrupt.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <thread>

namespace gsvloc {
namespace {

std::atomic<int> calls{0};
bool AlwaysStop() {
  ++calls;
  return true;
}
bool NeverStop() {
  ++calls;
  return false;
}

class InterruptTest : public ::testing::Test {
 protected:
  // The check is polled at most every 50 ms per thread: wait that out between tests.
  void SetUp() override { std::this_thread::sleep_for(std::chrono::milliseconds(60)); }
  void TearDown() override { SetInterruptCheck(nullptr); }
};

TEST_F(InterruptTest, NoCheckNeverInterrupts) {
  SetInterruptCheck(nullptr);
  EXPECT_FALSE(InterruptRequested());
  EXPECT_NO_THROW(ThrowIfInterrupted("loop"));
}

TEST_F(InterruptTest, ARequestIsThrownOnceAndNamesTheLoop) {
  SetInterruptCheck(&AlwaysStop);
  try {
    ThrowIfInterrupted("kvld_filter");
    FAIL() << "no Interrupted";
  } catch (const Interrupted& e) {
    EXPECT_STREQ(e.what(), "kvld_filter: interrupted");
  }
  // The check is polled at most every 50 ms: right after, nothing is pending.
  SetInterruptCheck(&NeverStop);
  EXPECT_NO_THROW(ThrowIfInterrupted("kvld_filter"));
}

TEST_F(InterruptTest, ARequestSeenWithoutThrowingStaysPending) {
  SetInterruptCheck(&AlwaysStop);
  // What a Ceres callback does: it sees the request and aborts the solve...
  ASSERT_TRUE(InterruptRequested());
  SetInterruptCheck(&NeverStop);
  // ...and the caller throws it after the solve returns, however much later.
  EXPECT_TRUE(InterruptRequested());
  EXPECT_THROW(ThrowIfInterrupted("LocalBundle.solve"), Interrupted);
  EXPECT_FALSE(InterruptRequested());
}

}  // namespace
}  // namespace gsvloc
