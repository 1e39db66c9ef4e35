// Equirectangular panorama -> rectilinear "virtual camera" view (gnomonic
// projection), and the geometry that ties panorama pixels to ENU directions.
//
// Convention (docs/conventions.md has the figure and a worked example):
//   World: local ENU, x east, y north, z up. Headings are degrees clockwise
//   from true north.
//   Panorama: a world direction with azimuth a (deg clockwise from north) and
//   elevation e (deg, up positive) lands at the continuous pixel
//     u = wrap(a - pano_heading_deg) / 360 * W + W / 2 - 0.5
//     v = (90 - e) / 180 * H - 0.5
//   with wrap() into [-180, 180) and pixel centres at integer coordinates.
//   Virtual camera: heading h, pitch p (positive looks up), roll r. A camera
//   ray is rotated by Rz(r) = [[cos r, -sin r, 0], [sin r, cos r, 0], [0, 0, 1]]
//   and then mapped to ENU by the matrix with columns
//     right   = (cos h, -sin h, 0)
//     down    = -(right x forward)
//     forward = (sin h cos p, cos h cos p, sin p).
//   Sampling is bilinear, wraps horizontally across the seam and clamps to the
//   edge rows vertically.
#ifndef GSVLOC_BACKPROJECT_H_
#define GSVLOC_BACKPROJECT_H_

#include <cstddef>
#include <cstdint>
#include <string>

#include <Eigen/Core>

#include "gsvloc/camera.h"

namespace gsvloc {

// A non-owning, strided view of an HxWxC image. Strides are in elements and
// may be negative.
template <typename T>
struct ImageView {
  const T* data = nullptr;
  int height = 0;
  int width = 0;
  int channels = 1;
  std::ptrdiff_t row_stride = 0;      // Elements between rows.
  std::ptrdiff_t col_stride = 0;      // Elements between columns.
  std::ptrdiff_t channel_stride = 1;  // Elements between channels.

  // A densely packed, row-major HxWxC view.
  static ImageView Packed(const T* data, int height, int width, int channels) {
    ImageView view;
    view.data = data;
    view.height = height;
    view.width = width;
    view.channels = channels;
    view.row_stride = static_cast<std::ptrdiff_t>(width) * channels;
    view.col_stride = channels;
    view.channel_stride = 1;
    return view;
  }
};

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

// The rotation that maps virtual-camera rays (OpenCV axes) to ENU, roll
// included.
Eigen::Matrix3d EnuFromVirtualCam(double heading_deg, double pitch_deg,
                                  double roll_deg);

// Continuous panorama pixel (u, v) of an ENU direction (need not be unit).
// u is in [-0.5, W - 0.5) and v in [-0.5, H - 0.5].
Eigen::Vector2d PanoPixelFromEnuDirection(const Eigen::Vector3d& dir_enu,
                                          int pano_width, int pano_height,
                                          double pano_heading_deg);

// Unit ENU direction of the continuous panorama pixel (u, v); the inverse of
// PanoPixelFromEnuDirection.
Eigen::Vector3d EnuDirectionFromPanoPixel(const Eigen::Vector2d& uv,
                                          int pano_width, int pano_height,
                                          double pano_heading_deg);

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
