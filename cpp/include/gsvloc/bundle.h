// Geometry of the pose stage: angular residuals on a panorama's sphere,
// triangulation of points from panoramas whose poses are fixed, the phone
// camera's pose by PnP, and the local bundle adjustment of a phone frame
// against nearby panoramas.
//
// Convention: ENU world, metres. A panorama's pose is enu_from_pano (its own
// frame: centre column north, row 0 zenith; see EnuFromPano in geometry.h)
// and its centre in ENU. Bearings are unit directions in the panorama's own
// frame, as EnuDirectionFromPanoPixel(uv, W, H, 0) gives them.
//
// This header includes the stage's parts: geometry.h (PanoPose,
// TangentBasis), cost_functions.h (the Ceres residuals, AngularResidual),
// triangulation.h, absolute_pose.h (PnP), relative_pose.h (the 8-point
// essential RANSAC) and local_bundle.h (the local bundle adjustment, its
// parameterisation, residual weighting and bounds).
#ifndef GSVLOC_BUNDLE_H_
#define GSVLOC_BUNDLE_H_

#include "gsvloc/absolute_pose.h"
#include "gsvloc/cost_functions.h"
#include "gsvloc/geometry.h"
#include "gsvloc/local_bundle.h"
#include "gsvloc/relative_pose.h"
#include "gsvloc/triangulation.h"

#endif  // GSVLOC_BUNDLE_H_
