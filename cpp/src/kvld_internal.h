// Constants and small helpers shared by the three parts of K-VLD (pyramid,
// VLD, graph). Internal: not part of the public headers.
#ifndef GSVLOC_SRC_KVLD_INTERNAL_H_
#define GSVLOC_SRC_KVLD_INTERNAL_H_

#include <cmath>

#include "fast_math.h"
#include "gsvloc/kvld_pyramid.h"
#include "gsvloc/threads.h"
#include "gsvloc/vld.h"

namespace gsvloc {
namespace internal {

constexpr int kDisks = VirtualLineDescriptor::kNumDisks;
constexpr int kBins = VirtualLineDescriptor::kNumBins;
constexpr int kOriBins = VirtualLineDescriptor::kNumOrientationBins;
constexpr int kHalfOriBins = kOriBins / 2;
constexpr int kOriBinsPerBin = kOriBins / kBins;  // 3
static_assert(kOriBins % kBins == 0 && kOriBinsPerBin % 2 == 1,
              "each 8-bin bin must be a whole, centred run of 24-bin bins");

constexpr double kTwoPi = 2.0 * M_PI;
// Reference constants: disks of radius <= 5 px are sampled on level 0 and
// the levels step by sqrt(2).
constexpr double kBaseRadiusPx = 5.0;
constexpr double kLevelStep = M_SQRT2;
constexpr float kMinDiskRadiusPx = 2.0f;
// exp(-d^2 / (kGaussianSpread * r^2)).
constexpr float kGaussianSpread = 4.5f;
constexpr float kDescriptorTermWeight = 0.36f;
constexpr float kOrientationTermWeight = 0.64f;
constexpr float kRejectedDistance = 128.0f;
// The reference's pixel indices sit half a pixel off OpenCV's keypoints.
constexpr float kReferencePixelOffset = 0.5f;

inline int ThreadCount(int requested) { return ResolveThreads(requested); }

// Direction of (x, y) in units of 2 pi / 24, in [0, 24); 0 for (0, 0).
// Branch-free, so that loops over it vectorise.
inline float AngleBins(float x, float y) {
  float bins = FastAtan2(y, x) * static_cast<float>(kOriBins / kTwoPi);
  bins = bins < 0.0f ? bins + kOriBins : bins;
  return bins >= kOriBins ? bins - kOriBins : bins;
}

inline bool ContrastAccepted(double contrast, double max_contrast) {
  return contrast > 0.0 && contrast <= max_contrast;
}

// The VLD from (x0, y0) to (x1, y1) in the reference's pixel frame (OpenCV
// coordinates + 0.5). Has an x86-64-v3 (AVX2, FMA) build chosen at run time.
void ComputeVldReferenceFrame(const KvldPyramid& pyramid, float x0, float y0,
                              float x1, float y1, VirtualLineDescriptor* vld);

// VldDistance in float, as the graph uses it.
float VldDistanceImpl(const VirtualLineDescriptor& v1,
                      const VirtualLineDescriptor& v2, double max_contrast);

}  // namespace internal
}  // namespace gsvloc

#endif  // GSVLOC_SRC_KVLD_INTERNAL_H_
