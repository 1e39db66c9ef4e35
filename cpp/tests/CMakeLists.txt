find_package(GTest CONFIG REQUIRED)
# The K-VLD tests read the shared image pairs.
gsvloc_find_opencv(imgcodecs)
include(GoogleTest)

add_executable(gsvloc_tests
  backproject_test.cc
  bundle_test.cc
  camera_test.cc
  cost_functions_test.cc
  features_test.cc
  geodesy_test.cc
  interrupt_test.cc
  kvld_test.cc
  relative_pose_test.cc
  render_test.cc
)
target_link_libraries(gsvloc_tests PRIVATE gsvloc_core opencv_imgcodecs GTest::gtest_main)
gtest_discover_tests(gsvloc_tests DISCOVERY_TIMEOUT 60)

# The FLANN version guard (cmake/FlannVersion.cmake, cpp/src/flann_version.h)
# accepts the FLANN this build uses and rejects another version, both at
# configure time and at compile time, naming the found and the required one.
set(GSVLOC_FAKE_FLANN_DIR "${CMAKE_CURRENT_BINARY_DIR}/fake_flann_1_10")
file(WRITE "${GSVLOC_FAKE_FLANN_DIR}/flann/config.h"
  "#define FLANN_VERSION_ \"1.10.0\"\n#define FLANN_VERSION_MAJOR_ 1\n#define FLANN_VERSION_MINOR_ 10\n"
  "#define FLANN_VERSION_PATCH_ 0\n")
add_test(NAME FlannVersion.ConfigureAcceptsTheInstalledFlann
  COMMAND ${CMAKE_COMMAND} -DGSVLOC_FLANN_INCLUDE_DIR=${GSVLOC_FLANN_INCLUDE_DIR}
          -P ${PROJECT_SOURCE_DIR}/cmake/FlannVersion.cmake)
add_test(NAME FlannVersion.ConfigureRejectsAnotherVersion
  COMMAND ${CMAKE_COMMAND} -DGSVLOC_FLANN_INCLUDE_DIR=${GSVLOC_FAKE_FLANN_DIR}
          -P ${PROJECT_SOURCE_DIR}/cmake/FlannVersion.cmake)
set_tests_properties(FlannVersion.ConfigureRejectsAnotherVersion PROPERTIES
  PASS_REGULAR_EXPRESSION "gsvloc needs FLANN 1\\.9\\.x .*found FLANN 1\\.10\\.0")
add_test(NAME FlannVersion.CompileAcceptsTheInstalledFlann
  COMMAND ${CMAKE_CXX_COMPILER} -std=c++17 -fsyntax-only -I${GSVLOC_FLANN_INCLUDE_DIR}
          -x c++ ${PROJECT_SOURCE_DIR}/cpp/src/flann_version.h)
add_test(NAME FlannVersion.CompileRejectsAnotherVersion
  COMMAND ${CMAKE_CXX_COMPILER} -std=c++17 -fsyntax-only -I${GSVLOC_FAKE_FLANN_DIR}
          -x c++ ${PROJECT_SOURCE_DIR}/cpp/src/flann_version.h)
set_tests_properties(FlannVersion.CompileRejectsAnotherVersion PROPERTIES
  PASS_REGULAR_EXPRESSION "gsvloc needs FLANN 1\\.9\\.x .*found FLANN 1\\.10\\.0")

# The set-up installs only the OpenCV module -dev packages, which have no
# OpenCVConfig.cmake: cmake/OpenCVModules.cmake then finds headers and libraries.
add_test(NAME OpenCVModules.FindsTheModulesWithoutOpenCVConfig
  COMMAND ${CMAKE_COMMAND} -S ${CMAKE_CURRENT_SOURCE_DIR}/opencv_fallback
          -B ${CMAKE_CURRENT_BINARY_DIR}/opencv_fallback -G ${CMAKE_GENERATOR}
          -DCMAKE_DISABLE_FIND_PACKAGE_OpenCV=ON -DGSVLOC_SOURCE_DIR=${PROJECT_SOURCE_DIR})
set_tests_properties(OpenCVModules.FindsTheModulesWithoutOpenCVConfig PROPERTIES
  PASS_REGULAR_EXPRESSION "OpenCV 4\\.[0-9]+\\.[0-9]+ \\(module headers and libraries, no OpenCVConfig\\.cmake\\): opencv_core;opencv_imgproc;opencv_features2d;opencv_calib3d;opencv_flann")
