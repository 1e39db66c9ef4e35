// Equirectangular panorama -> rectilinear "virtual camera" view (gnomonic
// projection).
//
// Convention: the panorama and virtual-camera conventions of geometry.h
// (docs/conventions.md has the figure and a worked example). Output pixel
// (x, y) samples the panorama (heading pano_heading_deg) along the ENU
// direction EnuFromVirtualCam(h, p, r) * ((x - cx) / fx, (y - cy) / fy, 1).
// Sampling is bilinear, wraps horizontally across the seam and clamps to the
// edge rows vertically.
//
// This header also brings in image.h (ImageView) and geometry.h (the
// panorama pixel <-> ENU direction maps), which the stage is built on.
#ifndef GSVLOC_BACKPROJECT_H_
#define GSVLOC_BACKPROJECT_H_

#include <cstddef>
#include <cstdint>
#include <string>

#include <Eigen/Core>

#include "gsvloc/camera.h"
#include "gsvloc/geometry.h"
#include "gsvloc/image.h"

namespace gsvloc {

// Which gather implementation renders the view. kAuto picks the fastest one
// this CPU and panorama layout allow; the others exist so that tests and
// benchmarks can compare them. All give the same pixels up to the rounding of
// intermediate sums (at most one level in uint8).
enum class BackprojectKernel {
  kAuto,
  kPortable,  // Plain C++, any type, layout and CPU.
  kSse2,      // Packed uint8 with 3 or 4 channels, x86-64.
  kAvx2,      // Packed uint8 with 3 or 4 channels, x86-64 with AVX2 and FMA.
};

// Whether `kernel` can run on this CPU (kAuto and kPortable always can).
bool KernelSupported(BackprojectKernel kernel);

struct BackprojectOptions {
  // Heading of the virtual camera's optical axis, deg clockwise from north.
  double heading_deg = 0.0;
  // Pitch of the optical axis above the horizon, deg; positive looks up.
  double pitch_deg = 0.0;
  // Roll about the optical axis, deg; see the convention above.
  double roll_deg = 0.0;
  // Heading of the panorama's centre column, deg clockwise from north.
  double pano_heading_deg = 0.0;
  // Worker threads; 0 uses the OpenMP default (OMP_NUM_THREADS).
  int num_threads = 0;
  // Gather implementation. A SIMD kernel that cannot serve the panorama's
  // dtype or layout falls back to kPortable.
  BackprojectKernel kernel = BackprojectKernel::kAuto;

  // True when every angle is finite, num_threads >= 0 and the kernel is
  // supported by this CPU.
  bool Check(std::string* error) const;
};

// Renders the view of `camera` into `out`, a packed row-major buffer of
// camera.height x camera.width x pano.channels elements. uint8 output is
// rounded to nearest. Throws std::invalid_argument on an invalid camera,
// options or panorama view (empty, channels not in {1, 3, 4}, null data).
void Backproject(const ImageView<std::uint8_t>& pano, const Camera& camera,
                 const BackprojectOptions& options, std::uint8_t* out);
void Backproject(const ImageView<float>& pano, const Camera& camera,
                 const BackprojectOptions& options, float* out);

}  // namespace gsvloc

#endif  // GSVLOC_BACKPROJECT_H_
