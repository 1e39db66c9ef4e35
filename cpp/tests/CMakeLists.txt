find_package(GTest CONFIG REQUIRED)
# The K-VLD tests read the shared image pairs.
find_package(OpenCV 4 REQUIRED COMPONENTS imgcodecs)
include(GoogleTest)

add_executable(gsvloc_tests
  backproject_test.cc
  bundle_test.cc
  camera_test.cc
  cost_functions_test.cc
  features_test.cc
  kvld_test.cc
  render_test.cc
)
target_link_libraries(gsvloc_tests PRIVATE gsvloc_core opencv_imgcodecs GTest::gtest_main)
gtest_discover_tests(gsvloc_tests DISCOVERY_TIMEOUT 60)
