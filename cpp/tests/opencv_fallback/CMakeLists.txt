# Configured by ctest (OpenCVModules.*) with find_package(OpenCV) disabled, as
# on a machine with only Debian's per-module OpenCV -dev packages.
cmake_minimum_required(VERSION 3.18)
project(gsvloc_opencv_fallback LANGUAGES CXX)
include(${GSVLOC_SOURCE_DIR}/cmake/OpenCVModules.cmake)
gsvloc_find_opencv(core imgproc features2d calib3d flann)
foreach(target IN LISTS OpenCV_LIBS)
  get_target_property(location ${target} IMPORTED_LOCATION)
  get_target_property(includes ${target} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT EXISTS "${location}" OR NOT EXISTS "${includes}/opencv2/core.hpp")
    message(FATAL_ERROR "${target}: library '${location}', headers '${includes}'")
  endif()
endforeach()
