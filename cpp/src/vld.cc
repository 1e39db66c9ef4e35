#include "gsvloc/vld.h"

#include "kvld_internal.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>

namespace gsvloc {
namespace internal {
namespace {

// exp(-u) for u in [0, 1 / 4.5]: Taylor to degree 5, relative error < 2e-7.
inline float ExpNegSmall(float u) {
  return 1.0f -
         u * (1.0f - u * (0.5f - u * (1.0f / 6.0f -
                                      u * (1.0f / 24.0f - u * (1.0f / 120.0f)))));
}

// The 24-bin histogram bin, nearest, of a gradient direction `angle_bins`
// relative to `main_bins` (both in bins, [0, 24)).
inline std::int32_t RelativeBin(float angle_bins, float main_bins) {
  float rel = angle_bins - main_bins;
  rel = rel < 0.0f ? rel + kOriBins : rel;
  const std::int32_t bin = static_cast<std::int32_t>(rel + 0.5f);  // Nearest.
  return bin >= kOriBins ? bin - kOriBins : bin;
}

// Adds weights[k] to bin bins[k] for k in [begin, end), alternating between
// the two histograms (shorter chains of dependent additions).
inline void Scatter(const float* weights, const std::int32_t* bins, int begin, int end,
                    float* __restrict hist0, float* __restrict hist1) {
  int k = begin;
  for (; k + 1 < end; k += 2) {
    hist0[bins[k]] += weights[k];
    hist1[bins[k + 1]] += weights[k + 1];
  }
  if (k < end) hist0[bins[k]] += weights[k];
}

// The rows of a disk of radius r about row yc that lie inside the level's
// one-pixel border, [*y_lo, *y_hi]; false when there are none (also for a NaN
// centre).
__attribute__((always_inline)) inline bool DiskRows(const KvldPyramid::Level& level, float yc, float r,
                                                    int* y_lo, int* y_hi) {
  const float lo = std::max(1.0f, std::ceil(yc - r));
  const float hi = std::min(static_cast<float>(level.height - 2), std::floor(yc + r));
  if (!(lo <= hi)) return false;
  *y_lo = static_cast<int>(lo);
  *y_hi = static_cast<int>(hi);
  return true;
}

// Row y of that disk: the squared row offset from the centre and the disk's
// half-width on the row; false when the row misses the disk.
__attribute__((always_inline)) inline bool DiskRow(int y, float yc, float r2, float* fy2, float* half) {
  const float fy = static_cast<float>(y) - yc;
  *fy2 = fy * fy;
  const float rest = r2 - *fy2;
  if (rest < 0.0f) return false;
  *half = std::sqrt(rest);
  return true;
}

// Accumulates one disk's 24-bin histogram of gradient directions relative to
// main_bins, weighted by the Gaussian of the distance to (xc, yc) times the
// gradient norm, into hist0 and hist1 (alternate pixels, which shortens the
// chains of dependent additions; the caller adds them). Pixels on the border
// or outside the level are skipped. Each row is done in two steps: weights and
// bins in a loop that vectorises, then the scatter into the histograms.
__attribute__((always_inline)) inline void DiskHistogram(
    const KvldPyramid::Level& level, float xc, float yc, float r,
    float main_bins, float* __restrict hist0, float* __restrict hist1) {
  constexpr int kChunk = 32;
  const float r2 = r * r;
  const float inv_spread = 1.0f / (kGaussianSpread * r2);
  int y_lo, y_hi;
  if (!DiskRows(level, yc, r, &y_lo, &y_hi)) return;
  const float x_min = 1.0f;
  const float x_max = static_cast<float>(level.width - 2);
  const int w = level.width;
  alignas(32) float weights[kChunk];
  alignas(32) std::int32_t bins[kChunk];
  for (int y = y_lo; y <= y_hi; ++y) {
    float fy2, half;
    if (!DiskRow(y, yc, r2, &fy2, &half)) continue;
    const float x_lo = std::max(x_min, std::ceil(xc - half));
    const float x_hi = std::min(x_max, std::floor(xc + half));
    if (!(x_lo <= x_hi)) continue;
    const std::size_t row = static_cast<std::size_t>(y) * w;
    const int x_end = static_cast<int>(x_hi) + 1;
    for (int x0 = static_cast<int>(x_lo); x0 < x_end; x0 += kChunk) {
      const int n = std::min(kChunk, x_end - x0);
      const float* mag = level.magnitude.data() + row + x0;
      const float* ang = level.angle_bins.data() + row + x0;
      const float fx0 = static_cast<float>(x0) - xc;
#pragma omp simd
      for (int k = 0; k < n; ++k) {
        const float fx = fx0 + static_cast<float>(k);
        const float d2 = fx * fx + fy2;
        const float weight = mag[k] * ExpNegSmall(d2 * inv_spread);
        weights[k] = d2 <= r2 ? weight : 0.0f;  // The reference keeps d <= r.
        bins[k] = RelativeBin(ang[k], main_bins);
      }
      Scatter(weights, bins, 0, n, hist0, hist1);
    }
  }
}

// DiskHistogram for the usual case: a level at least kLanes wide and a disk
// at most kLanes pixels across (radius < 7.5 level px; the level choice keeps
// it at most 7.07). Every row is done on the same kLanes columns, which stay
// inside the level, with a fixed-length loop that vectorises fully, and the
// Gaussian is separated: exp(-(fx^2 + fy^2) s) = exp(-fx^2 s) exp(-fy^2 s).
constexpr int kLanes = 16;
__attribute__((always_inline)) inline void DiskHistogramNarrow(
    const KvldPyramid::Level& level, float xc, float yc, float r,
    float main_bins, float* __restrict hist0, float* __restrict hist1) {
  const float r2 = r * r;
  const float inv_spread = 1.0f / (kGaussianSpread * r2);
  int y_lo, y_hi;
  if (!DiskRows(level, yc, r, &y_lo, &y_hi)) return;
  const int w = level.width;
  // First column of the lanes: the disk's first column, kept inside the row.
  const float first = std::min(std::max(std::ceil(xc - r), 0.0f),
                               static_cast<float>(w - kLanes));
  const int x_start = static_cast<int>(first);
  alignas(32) float fx2[kLanes];
  alignas(32) float gauss_x[kLanes];
  for (int k = 0; k < kLanes; ++k) {
    const float fx = (first + static_cast<float>(k)) - xc;
    fx2[k] = fx * fx;
    gauss_x[k] = ExpNegSmall(std::min(fx2[k], r2) * inv_spread);
  }
  const float x_min = 1.0f - first;  // Border columns, as lane indices.
  const float x_max = static_cast<float>(w - 2) - first;
  alignas(32) float weights[kLanes];
  alignas(32) std::int32_t bins[kLanes];
  for (int y = y_lo; y <= y_hi; ++y) {
    float fy2, half;
    if (!DiskRow(y, yc, r2, &fy2, &half)) continue;
    const float rest = r2 - fy2;
    const float k_lo = std::max(x_min, std::ceil(xc - half) - first);
    const float k_hi = std::min(x_max, std::floor(xc + half) - first);
    if (!(k_lo <= k_hi)) continue;
    const float gauss_y = ExpNegSmall(fy2 * inv_spread);
    const std::size_t row = static_cast<std::size_t>(y) * w + x_start;
    const float* mag = level.magnitude.data() + row;
    const float* ang = level.angle_bins.data() + row;
#pragma omp simd aligned(weights, bins, fx2, gauss_x : 32)
    for (int k = 0; k < kLanes; ++k) {
      const float weight = mag[k] * gauss_x[k] * gauss_y;
      weights[k] = fx2[k] <= rest ? weight : 0.0f;  // The reference: d <= r.
      bins[k] = RelativeBin(ang[k], main_bins);
    }
    Scatter(weights, bins, static_cast<int>(k_lo), static_cast<int>(k_hi) + 1, hist0, hist1);
  }
}

}  // namespace

// The VLD from (x0, y0) to (x1, y1) in the reference's pixel frame (OpenCV
// coordinates + 0.5).
__attribute__((target_clones("arch=x86-64-v3", "default"))) void
ComputeVldReferenceFrame(const KvldPyramid& pyramid, float x0, float y0,
                         float x1, float y1, VirtualLineDescriptor* vld) {
  vld->descriptor.fill(0.0f);
  vld->main_orientation.fill(0);
  vld->weight.fill(0.0f);
  const float dx = x1 - x0;
  const float dy = y1 - y0;
  const float length = std::sqrt(dx * dx + dy * dy);
  vld->length_px = length;
  vld->contrast = 0.0;
  const float radius = std::max(length / (kDisks + 1), kMinDiskRadiusPx);
  const int level_index = pyramid.LevelForRadius(radius);
  vld->level = level_index;
  if (!(length > 0.0f) || !std::isfinite(length)) return;
  const KvldPyramid::Level& level = pyramid.level(level_index);
  const float ratio = static_cast<float>(level.ratio);
  const float r = radius / ratio;
  const float main_bins = AngleBins(dx, dy);
  const bool narrow = level.width >= kLanes && 2.0f * r + 1.0f < kLanes;

  float raw_weight_sum = 0.0f;
  float descriptor_sum = 0.0f;
  for (int i = 0; i < kDisks; ++i) {
    float hist[kOriBins] = {};
    float hist_odd[kOriBins] = {};
    const float t = static_cast<float>(i + 1) / (kDisks + 1);
    const float xc = (x0 + t * dx) / ratio;
    const float yc = (y0 + t * dy) / ratio;
    if (narrow) {
      DiskHistogramNarrow(level, xc, yc, r, main_bins, hist, hist_odd);
    } else {
      DiskHistogram(level, xc, yc, r, main_bins, hist, hist_odd);
    }
    for (int b = 0; b < kOriBins; ++b) hist[b] += hist_odd[b];
    // Main orientation: the first bin maximising h[i] - h[i + 12].
    int best_bin = 0;
    float best = hist[0] - hist[kHalfOriBins];
    for (int b = 1; b < kOriBins; ++b) {
      const float value = hist[b] - hist[(b + kHalfOriBins) % kOriBins];
      if (value > best) {
        best = value;
        best_bin = b;
      }
    }
    vld->main_orientation[i] = best_bin;
    vld->weight[i] = best;
    raw_weight_sum += best;
    // The 45 deg bins have their edges on 15 deg bin edges: bin k gathers
    // the 15 deg bins 3k - 1, 3k and 3k + 1.
    for (int k = 0; k < kBins; ++k) {
      float sum = 0.0f;
      for (int j = -(kOriBinsPerBin / 2); j <= kOriBinsPerBin / 2; ++j) {
        sum += hist[(kOriBinsPerBin * k + j + kOriBins) % kOriBins];
      }
      vld->descriptor[i * kBins + k] = sum;
      descriptor_sum += sum;
    }
  }
  if (descriptor_sum != 0.0f) {
    const float inv = 1.0f / descriptor_sum;
    for (float& v : vld->descriptor) v *= inv;
  }
  vld->contrast = raw_weight_sum / (length / ratio);
  if (raw_weight_sum != 0.0f) {
    const float inv = 1.0f / raw_weight_sum;
    for (float& v : vld->weight) v *= inv;
  }
}

float VldDistanceImpl(const VirtualLineDescriptor& v1,
                      const VirtualLineDescriptor& v2, double max_contrast) {
  if (!ContrastAccepted(v1.contrast, max_contrast) ||
      !ContrastAccepted(v2.contrast, max_contrast)) {
    return kRejectedDistance;
  }
  float descriptor_term = 0.0f;
  for (int i = 0; i < kDisks * kBins; ++i) {
    descriptor_term += std::fabs(v1.descriptor[i] - v2.descriptor[i]);
  }
  float orientation_term = 0.0f;
  for (int i = 0; i < kDisks; ++i) {
    const int diff = std::abs(v1.main_orientation[i] - v2.main_orientation[i]);
    orientation_term += static_cast<float>(std::min(diff, kOriBins - diff)) *
                        (v1.weight[i] + v2.weight[i]);
  }
  return kDescriptorTermWeight * descriptor_term +
         kOrientationTermWeight / kOriBins * orientation_term;
}

}  // namespace internal

VirtualLineDescriptor ComputeVld(const KvldPyramid& pyramid, double from_x,
                                 double from_y, double to_x, double to_y) {
  VirtualLineDescriptor vld;
  const float o = internal::kReferencePixelOffset;
  internal::ComputeVldReferenceFrame(pyramid, static_cast<float>(from_x) + o,
                                     static_cast<float>(from_y) + o,
                                     static_cast<float>(to_x) + o,
                                     static_cast<float>(to_y) + o, &vld);
  return vld;
}

double VldDistance(const VirtualLineDescriptor& v1,
                   const VirtualLineDescriptor& v2, double max_contrast) {
  return internal::VldDistanceImpl(v1, v2, max_contrast);
}

}  // namespace gsvloc
