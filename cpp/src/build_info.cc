#include "gsvloc/build_info.h"

#include <ceres/version.h>
#include <flann/config.h>
#include <GeographicLib/Config.h>

#include <opencv2/core/utility.hpp>

#include <Eigen/Core>

namespace gsvloc {
namespace {

#define GSVLOC_STR_(x) #x
#define GSVLOC_STR(x) GSVLOC_STR_(x)

}  // namespace

std::map<std::string, std::string> BuildInfo() {
  return {
      {"gsvloc", GSVLOC_VERSION},
      {"build", GSVLOC_BUILD_KIND},
      {"eigen", GSVLOC_STR(EIGEN_WORLD_VERSION) "." GSVLOC_STR(
                    EIGEN_MAJOR_VERSION) "." GSVLOC_STR(EIGEN_MINOR_VERSION)},
      {"ceres", CERES_VERSION_STRING},
      {"opencv", cv::getVersionString()},
      {"flann", FLANN_VERSION_},
      {"geographiclib", GEOGRAPHICLIB_VERSION_STRING},
      {"openmp", GSVLOC_STR(_OPENMP)},
      {"compiler", __VERSION__},
  };
}

}  // namespace gsvloc
