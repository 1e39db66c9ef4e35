#include "gsvloc/camera.h"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>

namespace gsvloc {
namespace {

TEST(Camera, FromFovCentresThePrincipalPoint) {
  const Camera camera = Camera::FromFov(90.0, 640, 480);
  EXPECT_DOUBLE_EQ(camera.fx, 320.0);
  EXPECT_DOUBLE_EQ(camera.fy, 320.0);
  EXPECT_DOUBLE_EQ(camera.cx, 319.5);
  EXPECT_DOUBLE_EQ(camera.cy, 239.5);
  EXPECT_EQ(camera.width, 640);
  EXPECT_EQ(camera.height, 480);
  EXPECT_TRUE(camera.Check(nullptr));
}

TEST(Camera, FovRoundTrips) {
  for (const double hfov : {1.0, 30.0, 60.0, 90.0, 120.0, 179.0}) {
    const Camera camera = Camera::FromFov(hfov, 1920, 1080);
    EXPECT_NEAR(camera.HfovDeg(), hfov, 1e-9) << hfov;
    const double expected_vfov =
        2.0 * std::atan(540.0 / camera.fy) * 180.0 / M_PI;
    EXPECT_NEAR(camera.VfovDeg(), expected_vfov, 1e-9) << hfov;
  }
}

TEST(Camera, FromFovRejectsOutOfRange) {
  for (const double hfov : {0.0, -10.0, 180.0, 200.0,
                            std::numeric_limits<double>::quiet_NaN(),
                            std::numeric_limits<double>::infinity()}) {
    EXPECT_THROW(Camera::FromFov(hfov, 640, 480), std::invalid_argument)
        << hfov;
  }
  EXPECT_THROW(Camera::FromFov(60.0, 0, 480), std::invalid_argument);
  EXPECT_THROW(Camera::FromFov(60.0, 640, -1), std::invalid_argument);
}

TEST(Camera, CheckRules) {
  Camera good = Camera::FromFov(60.0, 640, 480);
  std::string error;
  ASSERT_TRUE(good.Check(&error)) << error;

  Camera bad = good;
  bad.fx = 0.0;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_NE(error.find("positive"), std::string::npos) << error;

  bad = good;
  bad.fy = -5.0;
  EXPECT_FALSE(bad.Check(&error));

  bad = good;
  bad.cx = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_NE(error.find("finite"), std::string::npos) << error;

  bad = good;
  bad.height = 0;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_NE(error.find("width and height"), std::string::npos) << error;

  // A null error pointer is allowed.
  EXPECT_FALSE(bad.Check(nullptr));
}

}  // namespace
}  // namespace gsvloc
