# Finds the OpenCV modules gsvloc links, with or without OpenCVConfig.cmake.
#
# Debian ships OpenCVConfig.cmake only in the libopencv-dev metapackage, which
# also installs every other module (contrib, VTK, HDF5, Open MPI). The set-up
# installs only the per-module -dev packages gsvloc uses, so when no config
# package is found this falls back to their headers and libraries.
#
#   gsvloc_find_opencv(core imgproc ...)
#
# sets OpenCV_LIBS (targets opencv_<module>) and OpenCV_VERSION in the caller.

macro(gsvloc_find_opencv)
  find_package(OpenCV 4 QUIET COMPONENTS ${ARGN})
  if(OpenCV_FOUND)
    message(STATUS "OpenCV ${OpenCV_VERSION} (${OpenCV_DIR}): ${OpenCV_LIBS}")
  else()
    _gsvloc_find_opencv_modules(${ARGN})
    message(STATUS "OpenCV ${OpenCV_VERSION} (module headers and libraries, no OpenCVConfig.cmake): ${OpenCV_LIBS}")
  endif()
endmacro()

function(_gsvloc_find_opencv_modules)
  find_path(GSVLOC_OPENCV_INCLUDE_DIR opencv2/core/version.hpp PATH_SUFFIXES opencv4)
  if(NOT GSVLOC_OPENCV_INCLUDE_DIR)
    message(FATAL_ERROR "gsvloc needs OpenCV 4 (core imgproc features2d calib3d flann): no "
                        "OpenCVConfig.cmake and no opencv2/core/version.hpp found. On Debian: "
                        "apt-get install libopencv-core-dev libopencv-imgproc-dev "
                        "libopencv-features2d-dev libopencv-calib3d-dev libopencv-flann-dev")
  endif()
  file(STRINGS "${GSVLOC_OPENCV_INCLUDE_DIR}/opencv2/core/version.hpp" lines
       REGEX "^#define CV_VERSION_(MAJOR|MINOR|REVISION) +[0-9]+")
  set(version "")
  foreach(part MAJOR MINOR REVISION)
    foreach(line IN LISTS lines)
      if(line MATCHES "^#define CV_VERSION_${part} +([0-9]+)")
        list(APPEND version "${CMAKE_MATCH_1}")
      endif()
    endforeach()
  endforeach()
  list(JOIN version "." version)
  if(NOT version MATCHES "^4\\.")
    message(FATAL_ERROR "gsvloc needs OpenCV 4; found '${version}' in ${GSVLOC_OPENCV_INCLUDE_DIR}")
  endif()
  set(libs "")
  foreach(module IN LISTS ARGN)
    if(NOT TARGET opencv_${module})
      find_library(GSVLOC_OPENCV_${module}_LIBRARY opencv_${module})
      if(NOT GSVLOC_OPENCV_${module}_LIBRARY)
        message(FATAL_ERROR "gsvloc needs the OpenCV module '${module}' (libopencv_${module}.so); "
                            "on Debian: apt-get install libopencv-${module}-dev")
      endif()
      add_library(opencv_${module} UNKNOWN IMPORTED GLOBAL)
      set_target_properties(opencv_${module} PROPERTIES
        IMPORTED_LOCATION "${GSVLOC_OPENCV_${module}_LIBRARY}"
        INTERFACE_INCLUDE_DIRECTORIES "${GSVLOC_OPENCV_INCLUDE_DIR}")
    endif()
    list(APPEND libs opencv_${module})
  endforeach()
  set(OpenCV_LIBS ${libs} PARENT_SCOPE)
  set(OpenCV_VERSION ${version} PARENT_SCOPE)
endfunction()
