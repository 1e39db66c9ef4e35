// K-VLD's virtual line descriptor (VLD) and its distance, building blocks of
// KvldFilter exposed for tests and diagnostics (see kvld.h for the
// conventions).
#ifndef GSVLOC_VLD_H_
#define GSVLOC_VLD_H_

#include <array>

#include "gsvloc/kvld_pyramid.h"

namespace gsvloc {

// The virtual line descriptor of the segment from one keypoint to another:
// 10 disks centred at (i + 1) / 11 of the segment, radius max(L / 11, 2) px,
// sampled on the level LevelForRadius(radius). Pixels are weighted by
// exp(-d^2 / (4.5 r^2)) times the gradient norm, and binned by the gradient
// direction relative to the segment direction.
struct VirtualLineDescriptor {
  static constexpr int kNumDisks = 10;
  static constexpr int kNumBins = 8;               // Per disk, 45 deg each.
  static constexpr int kNumOrientationBins = 24;   // 15 deg each.
  // 8-bin orientation histograms of the 10 disks, L1-normalised together.
  std::array<float, kNumDisks * kNumBins> descriptor{};
  // Per disk, the 24-bin orientation i maximising h[i] - h[i + 12].
  std::array<int, kNumDisks> main_orientation{};
  // Per disk, that maximum; the 10 L1-normalised.
  std::array<float, kNumDisks> weight{};
  // Sum of the raw weights / (L / level ratio); 0 for a zero-length segment.
  double contrast = 0.0;
  double length_px = 0.0;  // L, original pixels.
  int level = 0;           // Pyramid level sampled.
};

// The VLD from (from_x, from_y) to (to_x, to_y), OpenCV pixel coordinates.
// Disk pixels outside the image (or on its one-pixel border) are skipped.
VirtualLineDescriptor ComputeVld(const KvldPyramid& pyramid, double from_x,
                                 double from_y, double to_x, double to_y);

// 128 when either contrast is > max_contrast or <= 0; otherwise
// 0.36 * sum |d1 - d2| over the 80 descriptor values
// + 0.64 / 24 * sum_i min(|p1 - p2|, 24 - |p1 - p2|) * (w1_i + w2_i).
double VldDistance(const VirtualLineDescriptor& v1,
                   const VirtualLineDescriptor& v2,
                   double max_contrast = 300.0);

}  // namespace gsvloc

#endif  // GSVLOC_VLD_H_
