# The FLANN version gsvloc builds against.
#
# cpp/src/features.cc makes FLANN's randomised kd-tree forest deterministic by
# specialising flann::KDTreeIndex<Distance>::buildIndexImpl(), a private
# member whose body is copied from FLANN 1.9 and uses that version's private
# fields. Another FLANN may build its trees differently, so the build stops
# with a clear message instead of producing a matcher that is silently no
# longer seeded. cpp/src/flann_version.h holds the same rule as a
# static_assert on FLANN_VERSION_MAJOR_ / FLANN_VERSION_MINOR_.
#
# include() this file and call
#   gsvloc_check_flann_version(<dir holding flann/config.h>
#                              [PKG_CONFIG_VERSION <version pkg-config reports>])
# or run it as a script (cpp/tests runs it this way):
#   cmake -DGSVLOC_FLANN_INCLUDE_DIR=<dir> -P cmake/FlannVersion.cmake

# Keep in step with cpp/src/flann_version.h.
set(GSVLOC_FLANN_REQUIRED_MAJOR 1)
set(GSVLOC_FLANN_REQUIRED_MINOR 9)

function(gsvloc_check_flann_version include_dir)
  cmake_parse_arguments(PARSE_ARGV 1 ARG "" "PKG_CONFIG_VERSION" "")
  set(required "${GSVLOC_FLANN_REQUIRED_MAJOR}.${GSVLOC_FLANN_REQUIRED_MINOR}")
  set(why "cpp/src/features.cc specialises a private member of FLANN ${required}'s KDTreeIndex to seed its forests")
  set(header "${include_dir}/flann/config.h")
  if(NOT EXISTS "${header}")
    message(FATAL_ERROR "gsvloc needs FLANN ${required}.x (${why}); no flann/config.h in '${include_dir}'")
  endif()
  file(STRINGS "${header}" lines REGEX "^#define FLANN_VERSION_ \"[^\"]*\"")
  set(found "")
  if(lines)
    list(GET lines 0 line)
    string(REGEX REPLACE "^#define FLANN_VERSION_ \"([^\"]*)\".*$" "\\1" found "${line}")
  endif()
  set(pattern "^${GSVLOC_FLANN_REQUIRED_MAJOR}\\.${GSVLOC_FLANN_REQUIRED_MINOR}(\\.|$)")
  if(NOT found MATCHES "${pattern}")
    if(found STREQUAL "")
      set(found "an unknown version (no FLANN_VERSION_)")
    endif()
    message(FATAL_ERROR "gsvloc needs FLANN ${required}.x (${why}); found FLANN ${found} in ${header}")
  endif()
  if(DEFINED ARG_PKG_CONFIG_VERSION AND NOT ARG_PKG_CONFIG_VERSION STREQUAL ""
     AND NOT ARG_PKG_CONFIG_VERSION MATCHES "${pattern}")
    message(FATAL_ERROR "gsvloc needs FLANN ${required}.x (${why}); found FLANN ${ARG_PKG_CONFIG_VERSION} "
                        "(pkg-config flann) beside FLANN ${found} in ${header}")
  endif()
  message(STATUS "FLANN ${found} (${header}): the required ${required}.x")
endfunction()

if(CMAKE_SCRIPT_MODE_FILE STREQUAL CMAKE_CURRENT_LIST_FILE)
  gsvloc_check_flann_version("${GSVLOC_FLANN_INCLUDE_DIR}")
endif()
