find_package(GTest CONFIG REQUIRED)
include(GoogleTest)

add_executable(gsvloc_tests
  backproject_test.cc
  camera_test.cc
  features_test.cc
  render_test.cc
)
target_link_libraries(gsvloc_tests PRIVATE gsvloc_core GTest::gtest_main)
gtest_discover_tests(gsvloc_tests DISCOVERY_TIMEOUT 60)
