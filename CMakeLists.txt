cmake_minimum_required(VERSION 3.18)
project(gsvloc VERSION 0.1.0 LANGUAGES CXX)

option(GSVLOC_BUILD_PYTHON "Build the gsvloc._core Python extension" ON)
option(GSVLOC_BUILD_TESTS "Build the GoogleTest unit tests (run with ctest)" OFF)
option(GSVLOC_BUILD_BENCH "Build the Google Benchmark microbenchmarks" OFF)
option(GSVLOC_PORTABLE "Build the self-contained extension of the portable wheel (scripts/wheel.sh): \
static OpenCV, Ceres and GeographicLib from CMAKE_PREFIX_PATH, static libstdc++ and libgcc, \
no symbol of theirs exported" OFF)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# --- Dependencies (Debian 12 packages; see third_party_notes.md) -------------
# The portable wheel finds the same libraries, built static by scripts/wheel.sh,
# first on CMAKE_PREFIX_PATH and PKG_CONFIG_PATH.
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Ceres 2.0 REQUIRED)
include(cmake/OpenCVModules.cmake)
gsvloc_find_opencv(core imgproc features2d calib3d flann)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(PkgConfig REQUIRED)
# GeographicLib ships no CMake package config on Debian; pkg-config does.
pkg_check_modules(GEOGRAPHICLIB REQUIRED IMPORTED_TARGET geographiclib)

# FLANN must be 1.9.x: cpp/src/features.cc specialises a private member of its
# KDTreeIndex (see cmake/FlannVersion.cmake). The header's FLANN_VERSION_ is
# what the core compiles against; pkg-config's version, when it has one, must
# agree.
# The core uses FLANN's C++ API, which is header-only; its headers compile in
# LZ4 (index serialization), the one library it needs.
include(cmake/FlannVersion.cmake)
find_path(GSVLOC_FLANN_INCLUDE_DIR flann/config.h HINTS $ENV{GSVLOC_FLANN_INCLUDE_DIR})
pkg_check_modules(GSVLOC_FLANN_PC QUIET flann)
gsvloc_check_flann_version("${GSVLOC_FLANN_INCLUDE_DIR}" PKG_CONFIG_VERSION "${GSVLOC_FLANN_PC_VERSION}")
if(GSVLOC_PORTABLE)
  find_library(GSVLOC_LZ4_LIBRARY NAMES liblz4.a REQUIRED)
else()
  find_library(GSVLOC_LZ4_LIBRARY NAMES lz4 REQUIRED)
endif()
add_library(gsvloc_flann INTERFACE)
target_include_directories(gsvloc_flann SYSTEM INTERFACE ${GSVLOC_FLANN_INCLUDE_DIR})
target_link_libraries(gsvloc_flann INTERFACE ${GSVLOC_LZ4_LIBRARY})

# --- Core library (no pybind11 here) -----------------------------------------
add_library(gsvloc_core STATIC
  cpp/src/absolute_pose.cc
  cpp/src/backproject.cc
  cpp/src/build_info.cc
  cpp/src/bundle_init.cc
  cpp/src/camera.cc
  cpp/src/features.cc
  cpp/src/geodesy.cc
  cpp/src/geometry.cc
  cpp/src/interrupt.cc
  cpp/src/kvld.cc
  cpp/src/kvld_graph.cc
  cpp/src/kvld_pyramid.cc
  cpp/src/local_bundle.cc
  cpp/src/relative_pose.cc
  cpp/src/render.cc
  cpp/src/triangulation.cc
  cpp/src/vld.cc
)
target_include_directories(gsvloc_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/cpp/include>)
target_link_libraries(gsvloc_core PUBLIC
  Eigen3::Eigen
  Ceres::ceres
  ${OpenCV_LIBS}
  gsvloc_flann
  PkgConfig::GEOGRAPHICLIB
  OpenMP::OpenMP_CXX)
target_compile_definitions(gsvloc_core PUBLIC GSVLOC_VERSION="${PROJECT_VERSION}")
if(GSVLOC_PORTABLE)
  # EIGEN_MPL2_ONLY: any Eigen header that is not MPL-2.0 stops the build.
  target_compile_definitions(gsvloc_core PUBLIC GSVLOC_BUILD_KIND="portable" EIGEN_MPL2_ONLY)
else()
  target_compile_definitions(gsvloc_core PUBLIC GSVLOC_BUILD_KIND="system")
endif()
# Ceres built with miniglog (the portable wheel's) has no glog flags to set.
if(CERES_USES_MINIGLOG)
  target_compile_definitions(gsvloc_core PUBLIC GSVLOC_CERES_MINIGLOG=1)
endif()
# Both flags let the back-projection row loop vectorise (sqrt without errno,
# selects without FP-trap semantics); the core reads neither errno nor FP traps.
target_compile_options(gsvloc_core PRIVATE -Wall -Wextra -fno-math-errno
  -fno-trapping-math)

# --- Python extension ---------------------------------------------------------
if(GSVLOC_BUILD_PYTHON)
  find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_core MODULE
    cpp/bindings/bind_backproject.cc
    cpp/bindings/bind_bundle.cc
    cpp/bindings/bind_camera.cc
    cpp/bindings/bind_features.cc
    cpp/bindings/bind_geodesy.cc
    cpp/bindings/bind_kvld.cc
    cpp/bindings/bind_render.cc
    cpp/bindings/class_guards.cc
    cpp/bindings/helpers.cc
    cpp/bindings/module.cc
  )
  target_link_libraries(_core PRIVATE gsvloc_core)
  if(GSVLOC_PORTABLE)
    # Only glibc and libgomp stay shared; the static libraries' symbols stay
    # private, so they cannot clash with another copy (cv2's) in the process.
    # arc4random (glibc 2.36) is redirected to getrandom: cpp/portable/glibc_compat.cc.
    target_sources(_core PRIVATE cpp/portable/glibc_compat.cc)
    target_link_options(_core PRIVATE -static-libstdc++ -static-libgcc
                        LINKER:--exclude-libs,ALL LINKER:--as-needed LINKER:--wrap=arc4random)
  endif()
  install(TARGETS _core LIBRARY DESTINATION gsvloc)
endif()

# --- C++ unit tests -------------------------------------------------------------
if(GSVLOC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(cpp/tests)
endif()

# --- Microbenchmarks ------------------------------------------------------------
if(GSVLOC_BUILD_BENCH)
  add_subdirectory(bench)
endif()
