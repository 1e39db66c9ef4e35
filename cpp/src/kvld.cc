#include "gsvloc/kvld.h"

#include "fast_math.h"
#include "gsvloc/threads.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace gsvloc {
namespace {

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

int ThreadCount(int requested) { return ResolveThreads(requested); }

// Direction of (x, y) in units of 2 pi / 24, in [0, 24); 0 for (0, 0).
// Branch-free, so that loops over it vectorise.
inline float AngleBins(float x, float y) {
  float bins = internal::FastAtan2(y, x) * static_cast<float>(kOriBins / kTwoPi);
  bins = bins < 0.0f ? bins + kOriBins : bins;
  return bins >= kOriBins ? bins - kOriBins : bins;
}

// exp(-u) for u in [0, 1 / 4.5]: Taylor to degree 5, relative error < 2e-7.
inline float ExpNegSmall(float u) {
  return 1.0f -
         u * (1.0f - u * (0.5f - u * (1.0f / 6.0f -
                                      u * (1.0f / 24.0f - u * (1.0f / 120.0f)))));
}

// Central-difference gradients of one interior row (x in [1, width - 2]).
__attribute__((target_clones("arch=x86-64-v3", "default"))) void GradientRow(
    const float* __restrict up, const float* __restrict mid,
    const float* __restrict down, int width, float* __restrict magnitude,
    float* __restrict angle_bins) {
#pragma omp simd
  for (int x = 1; x < width - 1; ++x) {
    const float gx = mid[x + 1] - mid[x - 1];
    const float gy = down[x] - up[x];
    magnitude[x] = std::sqrt(gx * gx + gy * gy);
    angle_bins[x] = AngleBins(gx, gy);
  }
}

void ComputeGradients(const std::vector<float>& image, int width, int height,
                      int num_threads, KvldPyramid::Level* level) {
  level->width = width;
  level->height = height;
  const std::size_t n = static_cast<std::size_t>(width) * height;
  level->magnitude.assign(n, 0.0f);
  level->angle_bins.assign(n, 0.0f);
  if (width < 3 || height < 3) return;
#pragma omp parallel for num_threads(num_threads) schedule(static)
  for (int y = 1; y < height - 1; ++y) {
    const std::size_t row = static_cast<std::size_t>(y) * width;
    GradientRow(image.data() + row - width, image.data() + row,
                image.data() + row + width, width,
                level->magnitude.data() + row, level->angle_bins.data() + row);
  }
}

// The source pixels and overlap weights of one output pixel of an exact
// area average: output i covers [i * ratio, (i + 1) * ratio) of the input.
struct BoxTaps {
  static constexpr int kMaxTaps = 3;  // Enough for ratio sqrt(2).
  int first = 0;
  int count = 0;
  float weight[kMaxTaps] = {};
};

std::vector<BoxTaps> MakeBoxTaps(int out_size, int in_size, double ratio) {
  std::vector<BoxTaps> taps(out_size);
  for (int i = 0; i < out_size; ++i) {
    const double lo = i * ratio;
    const double hi = std::min((i + 1) * ratio, static_cast<double>(in_size));
    BoxTaps& t = taps[i];
    t.first = static_cast<int>(lo);
    for (int s = t.first; s < in_size && s < hi && t.count < BoxTaps::kMaxTaps;
         ++s) {
      const double overlap = std::min(hi, s + 1.0) - std::max(lo, 1.0 * s);
      t.weight[t.count++] = static_cast<float>(overlap / ratio);
    }
  }
  return taps;
}

// Exact area average of `in` over boxes of ratio x ratio pixels (ratio in
// [1, 1.5]), separably: rows first, then columns.
void BoxDownsample(const std::vector<float>& in, int in_width, int in_height,
                   double ratio, int out_width, int out_height, int num_threads,
                   std::vector<float>* out) {
  const std::vector<BoxTaps> x_taps = MakeBoxTaps(out_width, in_width, ratio);
  const std::vector<BoxTaps> y_taps = MakeBoxTaps(out_height, in_height, ratio);
  std::vector<float> rows(static_cast<std::size_t>(in_height) * out_width);
  out->assign(static_cast<std::size_t>(out_width) * out_height, 0.0f);
#pragma omp parallel num_threads(num_threads)
  {
#pragma omp for schedule(static)
    for (int y = 0; y < in_height; ++y) {
      const float* src = in.data() + static_cast<std::size_t>(y) * in_width;
      float* dst = rows.data() + static_cast<std::size_t>(y) * out_width;
      for (int i = 0; i < out_width; ++i) {
        const BoxTaps& t = x_taps[i];
        float sum = 0.0f;
        for (int k = 0; k < t.count; ++k) sum += t.weight[k] * src[t.first + k];
        dst[i] = sum;
      }
    }
#pragma omp for schedule(static)
    for (int j = 0; j < out_height; ++j) {
      const BoxTaps& t = y_taps[j];
      float* dst = out->data() + static_cast<std::size_t>(j) * out_width;
      for (int k = 0; k < t.count; ++k) {
        const float* src =
            rows.data() + static_cast<std::size_t>(t.first + k) * out_width;
        const float w = t.weight[k];
#pragma omp simd
        for (int i = 0; i < out_width; ++i) dst[i] += w * src[i];
      }
    }
  }
}

// The mean of each 2 x 2 block of `in`: the area average at twice the ratio.
void HalveByTwo(const std::vector<float>& in, int in_width, int out_width,
                int out_height, int num_threads, std::vector<float>* out) {
  out->resize(static_cast<std::size_t>(out_width) * out_height);
#pragma omp parallel for num_threads(num_threads) schedule(static)
  for (int j = 0; j < out_height; ++j) {
    const float* r0 = in.data() + static_cast<std::size_t>(2 * j) * in_width;
    const float* r1 = r0 + in_width;
    float* dst = out->data() + static_cast<std::size_t>(j) * out_width;
#pragma omp simd
    for (int i = 0; i < out_width; ++i) {
      dst[i] = 0.25f * ((r0[2 * i] + r0[2 * i + 1]) + (r1[2 * i] + r1[2 * i + 1]));
    }
  }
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
  const float y_lo = std::max(1.0f, std::ceil(yc - r));
  const float y_hi = std::min(static_cast<float>(level.height - 2),
                              std::floor(yc + r));
  if (!(y_lo <= y_hi)) return;  // Also false for NaN.
  const float x_min = 1.0f;
  const float x_max = static_cast<float>(level.width - 2);
  const int w = level.width;
  alignas(32) float weights[kChunk];
  alignas(32) std::int32_t bins[kChunk];
  for (int y = static_cast<int>(y_lo); y <= static_cast<int>(y_hi); ++y) {
    const float fy = static_cast<float>(y) - yc;
    const float fy2 = fy * fy;
    const float rest = r2 - fy2;
    if (rest < 0.0f) continue;
    const float half = std::sqrt(rest);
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
  const float y_lo = std::max(1.0f, std::ceil(yc - r));
  const float y_hi = std::min(static_cast<float>(level.height - 2),
                              std::floor(yc + r));
  if (!(y_lo <= y_hi)) return;  // Also false for NaN.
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
  for (int y = static_cast<int>(y_lo); y <= static_cast<int>(y_hi); ++y) {
    const float fy = static_cast<float>(y) - yc;
    const float fy2 = fy * fy;
    const float rest = r2 - fy2;
    if (rest < 0.0f) continue;
    const float half = std::sqrt(rest);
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

inline bool ContrastAccepted(double contrast, double max_contrast) {
  return contrast > 0.0 && contrast <= max_contrast;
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

// What the geometric check needs of one match.
struct MatchGeometry {
  float ax, ay;  // Keypoint in image a.
  float bx, by;  // Keypoint in image b.
  // Scale ratio (b / a) times cos and sin of the orientation difference
  // (b - a): maps a vector of image a into image b.
  float sc, ss;
};

MatchGeometry MakeMatchGeometry(const Features& a, const Features& b, int ia,
                                int ib) {
  MatchGeometry g;
  g.ax = a.xy[2 * ia];
  g.ay = a.xy[2 * ia + 1];
  g.bx = b.xy[2 * ib];
  g.by = b.xy[2 * ib + 1];
  const double angle = static_cast<double>(b.orientation_rad[ib]) -
                       static_cast<double>(a.orientation_rad[ia]);
  const double scale = static_cast<double>(b.scale[ib]) / a.scale[ia];
  g.sc = static_cast<float>(scale * std::cos(angle));
  g.ss = static_cast<float>(scale * std::sin(angle));
  return g;
}

inline float RelativeGeometricError(const MatchGeometry& m1,
                                    const MatchGeometry& m2) {
  const float ax = m1.ax - m2.ax;
  const float ay = m1.ay - m2.ay;
  const float bx = m1.bx - m2.bx;
  const float by = m1.by - m2.by;
  const float length_b = std::sqrt(bx * bx + by * by);
  float px = m1.sc * ax - m1.ss * ay;
  float py = m1.ss * ax + m1.sc * ay;
  const float d1 = std::sqrt(px * px + py * py);
  const float e1 = std::sqrt((px - bx) * (px - bx) + (py - by) * (py - by));
  px = m2.sc * ax - m2.ss * ay;
  py = m2.ss * ax + m2.sc * ay;
  const float d2 = std::sqrt(px * px + py * py);
  const float e2 = std::sqrt((px - bx) * (px - bx) + (py - by) * (py - by));
  return std::min(e1 / std::min(d1, length_b), e2 / std::min(d2, length_b));
}

// Matches bucketed by one image's keypoint into square cells of the
// neighbourhood range, so that every match within the range of a point lies
// in the 3 x 3 cells around it.
class MatchGrid {
 public:
  void Build(const std::vector<float>& xs, const std::vector<float>& ys,
             int image_width, int image_height, float range) {
    // Keypoints lie in [-0.5, W - 0.5]; at most 1024 cells a side.
    const float extent_x = static_cast<float>(image_width) + 1.0f;
    const float extent_y = static_cast<float>(image_height) + 1.0f;
    float cell = std::max(range, 1.0f);
    cell = std::max(cell, std::max(extent_x, extent_y) / 1024.0f);
    if (!std::isfinite(cell)) cell = std::max(extent_x, extent_y);
    inv_cell_ = 1.0f / cell;
    nx_ = std::max(1, static_cast<int>(std::ceil(extent_x * inv_cell_)));
    ny_ = std::max(1, static_cast<int>(std::ceil(extent_y * inv_cell_)));
    const int n = static_cast<int>(xs.size());
    std::vector<int> cell_of(n);
    start_.assign(static_cast<std::size_t>(nx_) * ny_ + 1, 0);
    for (int i = 0; i < n; ++i) {
      cell_of[i] = CellX(xs[i]) + nx_ * CellY(ys[i]);
      ++start_[cell_of[i] + 1];
    }
    for (std::size_t c = 1; c < start_.size(); ++c) start_[c] += start_[c - 1];
    items_.resize(n);
    std::vector<int> fill(start_.begin(), start_.end() - 1);
    for (int i = 0; i < n; ++i) items_[fill[cell_of[i]]++] = i;
  }

  // Calls f(j) for every match in the 3 x 3 cells around (x, y), in a fixed
  // order.
  template <typename F>
  void ForEachNear(float x, float y, F&& f) const {
    const int cx = CellX(x);
    const int cy = CellY(y);
    for (int gy = std::max(0, cy - 1); gy <= std::min(ny_ - 1, cy + 1); ++gy) {
      for (int gx = std::max(0, cx - 1); gx <= std::min(nx_ - 1, cx + 1);
           ++gx) {
        const int c = gx + nx_ * gy;
        for (int k = start_[c]; k < start_[c + 1]; ++k) f(items_[k]);
      }
    }
  }

 private:
  int CellX(float x) const { return Clamp((x + 0.5f) * inv_cell_, nx_); }
  int CellY(float y) const { return Clamp((y + 0.5f) * inv_cell_, ny_); }
  static int Clamp(float v, int n) {
    if (!(v >= 0.0f)) return 0;
    return v >= static_cast<float>(n) ? n - 1 : static_cast<int>(v);
  }

  float inv_cell_ = 1.0f;
  int nx_ = 1, ny_ = 1;
  std::vector<int> start_, items_;
};

inline std::uint64_t PairKey(int lo, int hi) {
  return (static_cast<std::uint64_t>(static_cast<std::uint32_t>(lo)) << 32) |
         static_cast<std::uint32_t>(hi);
}

// Matches walked per block when establishing consistent neighbours (fixed, so
// that the pairs evaluated do not depend on the thread count).
constexpr int kWalkBlock = 64;

// The graph filter of one call. The VLD distances of match pairs are cached
// across graph iterations and passes, keyed by the lower match index.
//
// Establishing a match's consistent neighbours needs VLDs, the expensive
// part. Both the K test and conflict resolution only need the count up to a
// target (k; for a match sharing a point, raised towards max_connection
// until its conflicts are settled) and the summed distance of the neighbours
// counted: a match walks its geometrically consistent neighbours nearest
// first and VLDs are computed only for the pairs the walk reaches before the
// target. Matches walk in index order, in blocks; pairs requested by a block
// are computed in parallel, then the block walks again, so later walks reuse
// earlier pairs. Counts and sums depend only on the neighbours' order and
// the target, not on the evaluation history.
class KvldGraph {
 public:
  KvldGraph(const KvldPyramid& image_a, const KvldPyramid& image_b,
            const Features& a, const Features& b,
            const std::vector<std::pair<int, int>>& matches,
            const KvldOptions& options)
      : image_a_(image_a), image_b_(image_b), a_(a), b_(b), matches_(matches),
        options_(options), num_threads_(ThreadCount(options.num_threads)),
        n_(static_cast<int>(matches.size())),
        prefix_length_(2 * options.max_connection) {
    geometry_.resize(n_);
    for (int i = 0; i < n_; ++i) {
      geometry_[i] = MakeMatchGeometry(a, b, matches[i].first, matches[i].second);
    }
    cache_.resize(n_);
    candidates_.resize(n_);
    truncated_.assign(n_, 0);
    valid_.assign(n_, 1);
    snapshot_.assign(n_, 1);
    count_.assign(n_, 0);
    vld_sum_.assign(n_, 0.0);
    score_.assign(n_, std::numeric_limits<double>::quiet_NaN());
  }

  // One run of the reference's KVLD(): every match starts valid.
  void RunPass(double inlier_rate, int k) {
    const double na = std::min<double>(a_.size(), n_);
    const double nb = std::min<double>(b_.size(), n_);
    range_a_ = static_cast<float>(std::sqrt(
        3.0 * image_a_.width() * image_a_.height() / (M_PI * inlier_rate * na)));
    range_b_ = static_cast<float>(std::sqrt(
        3.0 * image_b_.width() * image_b_.height() / (M_PI * inlier_rate * nb)));
    min_dist_ = static_cast<float>(options_.min_dist_px);
    std::vector<float> xs(n_), ys(n_);
    for (int i = 0; i < n_; ++i) {
      xs[i] = geometry_[i].ax;
      ys[i] = geometry_[i].ay;
    }
    grid_a_.Build(xs, ys, image_a_.width(), image_a_.height(), range_a_);
    for (int i = 0; i < n_; ++i) {
      xs[i] = geometry_[i].bx;
      ys[i] = geometry_[i].by;
    }
    grid_b_.Build(xs, ys, image_b_.width(), image_b_.height(), range_b_);
    BuildCandidateLists();

    std::fill(valid_.begin(), valid_.end(), 1);
    std::fill(count_.begin(), count_.end(), 0);
    std::fill(vld_sum_.begin(), vld_sum_.end(), 0.0);
    std::fill(score_.begin(), score_.end(),
              std::numeric_limits<double>::quiet_NaN());
    const int cap = options_.max_connection;
    const int target = options_.count_all_neighbours ? cap : std::min(k, cap);
    std::vector<int> order;
    std::vector<std::pair<int, int>> conflicts;
    bool change = true;
    while (change) {
      // Step 1: consistent neighbours among the matches valid now.
      snapshot_ = valid_;
      order.clear();
      for (int i = 0; i < n_; ++i) {
        if (valid_[i]) order.push_back(i);
      }
      EstablishNeighbours(order, target);
      // Step 2: the K test.
      change = PruneByCount(k);
      // Step 3: matches sharing a point, compared on counts up to
      // max_connection (of the same step-1 neighbours).
      if (options_.unique_match) {
        FindConflicts(&conflicts);
        if (!conflicts.empty()) {
          if (target < cap) CountConflictingMatches(conflicts, target);
          change |= ResolveConflicts(conflicts);
        }
      }
      // Step 4: re-scoring by geometry.
      if (options_.geometric_verification) change |= Rescore();
    }
  }

  void WriteResult(KvldResult* result) const {
    result->kept.assign(n_, 0);
    result->consistent_neighbours = count_;
    result->score.assign(n_, std::numeric_limits<double>::quiet_NaN());
    for (int i = 0; i < n_; ++i) {
      if (!valid_[i]) continue;
      result->kept[i] = 1;
      if (options_.geometric_verification) {
        result->score[i] = score_[i];
      } else if (count_[i] > 0) {
        result->score[i] = vld_sum_[i] / count_[i];
      }
    }
    result->num_vlds = static_cast<int>(std::min<long long>(
        num_vlds_, std::numeric_limits<int>::max()));
  }

  int num_valid() const {
    return static_cast<int>(std::count(valid_.begin(), valid_.end(), 1));
  }

 private:
  struct CacheEntry {
    int hi;
    float distance;
  };

  // Calls f(j, dist_a, dist_b) for every neighbour j of match i (among the
  // matches with valid[j], or all when valid is null), in a fixed order: more
  // than min_dist apart in both images and within range in at least one.
  template <typename F>
  void ForEachNeighbour(int i, const std::uint8_t* valid, F&& f) const {
    const MatchGeometry& gi = geometry_[i];
    grid_a_.ForEachNear(gi.ax, gi.ay, [&](int j) {
      if (j == i || (valid != nullptr && !valid[j])) return;
      const MatchGeometry& gj = geometry_[j];
      const float da = Distance(gi.ax, gi.ay, gj.ax, gj.ay);
      if (!(da < range_a_)) return;
      const float db = Distance(gi.bx, gi.by, gj.bx, gj.by);
      if (da > min_dist_ && db > min_dist_) f(j, da, db);
    });
    grid_b_.ForEachNear(gi.bx, gi.by, [&](int j) {
      if (j == i || (valid != nullptr && !valid[j])) return;
      const MatchGeometry& gj = geometry_[j];
      const float db = Distance(gi.bx, gi.by, gj.bx, gj.by);
      if (!(db < range_b_)) return;
      const float da = Distance(gi.ax, gi.ay, gj.ax, gj.ay);
      if (da < range_a_) return;  // Already visited from grid a.
      if (da > min_dist_ && db > min_dist_) f(j, da, db);
    });
  }

  static float Distance(float x0, float y0, float x1, float y1) {
    const float dx = x0 - x1;
    const float dy = y0 - y1;
    return std::sqrt(dx * dx + dy * dy);
  }

  // All neighbours of i that could be gvld-consistent with it (geometrically
  // consistent ones when geometric verification is on), nearest first: by
  // the sum of the keypoint distances in the two images, then by index.
  void SortedCandidates(int i, std::vector<std::pair<float, int>>* out) const {
    out->clear();
    const bool geometric = options_.geometric_verification;
    const float geometric_threshold =
        static_cast<float>(options_.geometric_threshold);
    ForEachNeighbour(i, nullptr, [&](int j, float da, float db) {
      if (geometric && !(RelativeGeometricError(geometry_[i], geometry_[j]) <
                         geometric_threshold)) {
        return;
      }
      out->emplace_back(da + db, j);
    });
    std::sort(out->begin(), out->end());
  }

  // Per pass: the first prefix_length_ sorted candidates of every match
  // (memory O(matches * max_connection)); a walk that needs more regenerates
  // the full list.
  void BuildCandidateLists() {
#pragma omp parallel num_threads(num_threads_)
    {
      std::vector<std::pair<float, int>> sorted;
#pragma omp for schedule(dynamic, 32)
      for (int i = 0; i < n_; ++i) {
        SortedCandidates(i, &sorted);
        const std::size_t keep =
            std::min(sorted.size(), static_cast<std::size_t>(prefix_length_));
        candidates_[i].resize(keep);
        for (std::size_t c = 0; c < keep; ++c) candidates_[i][c] = sorted[c].second;
        candidates_[i].shrink_to_fit();
        truncated_[i] = sorted.size() > keep;
      }
    }
  }

  // The cached VLD distance of the pair (lo < hi), NaN when not computed.
  float CachedDistance(int lo, int hi) const {
    const std::vector<CacheEntry>& list = cache_[lo];
    const auto it = std::lower_bound(
        list.begin(), list.end(), hi,
        [](const CacheEntry& e, int key) { return e.hi < key; });
    if (it == list.end() || it->hi != hi) {
      return std::numeric_limits<float>::quiet_NaN();
    }
    return it->distance;
  }

  // The VLD distance of the pair (lo < hi): VLDs from lo's keypoint to hi's
  // in both images.
  float ComputePairDistance(int lo, int hi) const {
    const int a_lo = matches_[lo].first, a_hi = matches_[hi].first;
    const int b_lo = matches_[lo].second, b_hi = matches_[hi].second;
    const float o = kReferencePixelOffset;
    VirtualLineDescriptor va, vb;
    ComputeVldReferenceFrame(image_a_, a_.xy[2 * a_lo] + o,
                             a_.xy[2 * a_lo + 1] + o, a_.xy[2 * a_hi] + o,
                             a_.xy[2 * a_hi + 1] + o, &va);
    if (!ContrastAccepted(va.contrast, options_.max_contrast)) {
      return kRejectedDistance;  // Early rejection: skip the second VLD.
    }
    ComputeVldReferenceFrame(image_b_, b_.xy[2 * b_lo] + o,
                             b_.xy[2 * b_lo + 1] + o, b_.xy[2 * b_hi] + o,
                             b_.xy[2 * b_hi + 1] + o, &vb);
    return VldDistanceImpl(va, vb, options_.max_contrast);
  }

  // Walks match i's candidates (valid in snapshot_) nearest first until
  // `target` gvld-consistent ones are counted or pending; unknown pairs on
  // the way are requested. Sets count_[i] and vld_sum_[i]; returns true when
  // it requested pairs.
  bool Walk(int i, int target, std::vector<std::pair<float, int>>* full,
            std::vector<std::uint64_t>* requests) {
    const float vld_threshold = static_cast<float>(options_.vld_threshold);
    int count = 0;
    int pending = 0;
    double sum = 0.0;
    const auto visit = [&](int j) {
      if (!snapshot_[j]) return;
      const int lo = std::min(i, j), hi = std::max(i, j);
      const float distance = CachedDistance(lo, hi);
      if (std::isnan(distance)) {
        requests->push_back(PairKey(lo, hi));
        ++pending;
      } else if (distance < vld_threshold) {
        ++count;
        sum += distance;
      }
    };
    const std::vector<int>& prefix = candidates_[i];
    for (std::size_t c = 0; c < prefix.size() && count + pending < target; ++c) {
      visit(prefix[c]);
    }
    if (count + pending < target && truncated_[i]) {
      SortedCandidates(i, full);
      for (std::size_t c = prefix.size();
           c < full->size() && count + pending < target; ++c) {
        visit((*full)[c].second);
      }
    }
    count_[i] = count;
    vld_sum_[i] = sum;
    return pending > 0;
  }

  // Step 1 for the matches in `order` (ascending): count_ and vld_sum_ with
  // the given target; see the class comment.
  void EstablishNeighbours(const std::vector<int>& order, int target) {
    std::vector<int> todo, next;
    std::vector<std::uint64_t> requests;
    std::vector<float> distances;
    for (std::size_t begin = 0; begin < order.size(); begin += kWalkBlock) {
      const std::size_t end = std::min(order.size(), begin + kWalkBlock);
      todo.assign(order.begin() + begin, order.begin() + end);
      while (!todo.empty()) {
        requests.clear();
        next.clear();
#pragma omp parallel num_threads(std::min<int>(num_threads_, todo.size()))
        {
          std::vector<std::pair<float, int>> full;
          std::vector<std::uint64_t> local_requests;
          std::vector<int> local_next;
#pragma omp for schedule(dynamic, 1) nowait
          for (int t = 0; t < static_cast<int>(todo.size()); ++t) {
            if (Walk(todo[t], target, &full, &local_requests)) {
              local_next.push_back(todo[t]);
            }
          }
#pragma omp critical(kvld_merge_requests)
          {
            requests.insert(requests.end(), local_requests.begin(),
                            local_requests.end());
            next.insert(next.end(), local_next.begin(), local_next.end());
          }
        }
        if (requests.empty()) break;
        std::sort(requests.begin(), requests.end());
        requests.erase(std::unique(requests.begin(), requests.end()),
                       requests.end());
        distances.resize(requests.size());
#pragma omp parallel for num_threads(std::min<int>(num_threads_, requests.size())) \
    schedule(dynamic, 1)
        for (std::size_t r = 0; r < requests.size(); ++r) {
          distances[r] = ComputePairDistance(
              static_cast<int>(requests[r] >> 32),
              static_cast<int>(requests[r] & 0xffffffffu));
        }
        num_vlds_ += static_cast<long long>(requests.size());
        // Requests are sorted by (lo, hi): append each lo's run, then merge.
        for (std::size_t r = 0; r < requests.size();) {
          const int lo = static_cast<int>(requests[r] >> 32);
          std::vector<CacheEntry>& list = cache_[lo];
          const std::size_t old_size = list.size();
          for (; r < requests.size() &&
                 static_cast<int>(requests[r] >> 32) == lo;
               ++r) {
            list.push_back({static_cast<int>(requests[r] & 0xffffffffu),
                            distances[r]});
          }
          std::inplace_merge(list.begin(), list.begin() + old_size, list.end(),
                             [](const CacheEntry& x, const CacheEntry& y) {
                               return x.hi < y.hi;
                             });
        }
        std::sort(next.begin(), next.end());
        todo.swap(next);
      }
    }
  }

  // Raises the counts of conflicting matches (all counted up to `target`)
  // until each conflict is decided as it would be with counts up to
  // max_connection: the target doubles for the pairs whose two counts both
  // reached it. A count below its target is exact, so once either count is
  // below the target the comparison of the two (and, on a tie, of their
  // sums over the same neighbours) cannot change.
  void CountConflictingMatches(const std::vector<std::pair<int, int>>& conflicts,
                               int target) {
    const int cap = options_.max_connection;
    std::vector<std::pair<int, int>> open(conflicts);
    std::vector<int> order;
    while (!open.empty() && target < cap) {
      target = std::min(cap, 2 * target);
      order.clear();
      for (const auto& [i, j] : open) {
        order.push_back(i);
        order.push_back(j);
      }
      std::sort(order.begin(), order.end());
      order.erase(std::unique(order.begin(), order.end()), order.end());
      EstablishNeighbours(order, target);
      open.erase(std::remove_if(open.begin(), open.end(),
                                [&](const std::pair<int, int>& p) {
                                  return count_[p.first] < target ||
                                         count_[p.second] < target;
                                }),
                 open.end());
    }
  }

  // Step 2: drop the valid matches with fewer than k consistent neighbours.
  bool PruneByCount(int k) {
    bool change = false;
    for (int i = 0; i < n_; ++i) {
      if (valid_[i] && count_[i] < k) {
        valid_[i] = 0;
        change = true;
      }
    }
    return change;
  }

  bool SameA(int i, int j) const {
    const int p = matches_[i].first, q = matches_[j].first;
    return a_.xy[2 * p] == a_.xy[2 * q] && a_.xy[2 * p + 1] == a_.xy[2 * q + 1];
  }
  bool SameB(int i, int j) const {
    const int p = matches_[i].second, q = matches_[j].second;
    return b_.xy[2 * p] == b_.xy[2 * q] && b_.xy[2 * p + 1] == b_.xy[2 * q + 1];
  }
  bool Conflict(int i, int j) const {
    if (matches_[i].first == matches_[j].first ||
        matches_[i].second == matches_[j].second) {
      return true;
    }
    return SameA(i, j) != SameB(i, j);
  }

  // The conflicting pairs (i < j) of valid matches, sorted. Every such pair
  // shares coordinates in a or in b: the valid matches are grouped by each
  // image's coordinates and the pairs within a group tested.
  void FindConflicts(std::vector<std::pair<int, int>>* pairs) const {
    pairs->clear();
    std::vector<int> order;
    for (int side = 0; side < 2; ++side) {
      order.clear();
      for (int i = 0; i < n_; ++i) {
        if (valid_[i]) order.push_back(i);
      }
      const std::vector<float>& xy = side == 0 ? a_.xy : b_.xy;
      const auto key = [&](int i) {
        const int p = side == 0 ? matches_[i].first : matches_[i].second;
        return std::make_pair(xy[2 * p], xy[2 * p + 1]);
      };
      std::sort(order.begin(), order.end(), [&](int i, int j) {
        const auto ki = key(i), kj = key(j);
        return ki != kj ? ki < kj : i < j;
      });
      for (std::size_t s = 0; s < order.size();) {
        std::size_t e = s + 1;
        while (e < order.size() && key(order[e]) == key(order[s])) ++e;
        for (std::size_t p = s; p < e; ++p) {
          for (std::size_t q = p + 1; q < e; ++q) {
            if (Conflict(order[p], order[q])) {
              pairs->emplace_back(order[p], order[q]);  // order[p] < order[q]
            }
          }
        }
        s = e;
      }
    }
    std::sort(pairs->begin(), pairs->end());
    pairs->erase(std::unique(pairs->begin(), pairs->end()), pairs->end());
  }

  // Of two valid conflicting matches, keeps the one with more consistent
  // neighbours, on a tie the one with the lower summed VLD distance (both on
  // a full tie). Pairs are visited in match-index order.
  bool ResolveConflicts(const std::vector<std::pair<int, int>>& pairs) {
    bool change = false;
    for (const auto& [i, j] : pairs) {
      if (!valid_[i] || !valid_[j]) continue;
      int loser = -1;
      if (count_[i] != count_[j]) {
        loser = count_[i] > count_[j] ? j : i;
      } else if (vld_sum_[i] != vld_sum_[j]) {
        loser = vld_sum_[i] > vld_sum_[j] ? i : j;
      }
      if (loser >= 0) {
        valid_[loser] = 0;
        change = true;
      }
    }
    return change;
  }

  // Step 4: score each valid match by its mean geometric error over all its
  // valid neighbours; drop it when few neighbours agree and the mean is high.
  bool Rescore() {
    std::vector<std::uint8_t> drop(n_, 0);
    const float geometric_threshold =
        static_cast<float>(options_.geometric_threshold);
#pragma omp parallel for num_threads(num_threads_) schedule(dynamic, 32)
    for (int i = 0; i < n_; ++i) {
      if (!valid_[i]) continue;
      double sum = 0.0;
      int n = 0;
      int good = 0;
      ForEachNeighbour(i, valid_.data(), [&](int j, float, float) {
        const float e = RelativeGeometricError(geometry_[i], geometry_[j]);
        sum += e;
        ++n;
        if (e < geometric_threshold) ++good;
      });
      // No neighbour: NaN, and kept (as in the reference); such a match has
      // no consistent neighbour left and goes at the next count.
      score_[i] = n > 0 ? sum / n : std::numeric_limits<double>::quiet_NaN();
      if (n > 0 && good < options_.rescore_fraction * n &&
          score_[i] > options_.rescore_mean) {
        drop[i] = 1;
      }
    }
    bool change = false;
    for (int i = 0; i < n_; ++i) {
      if (drop[i]) {
        valid_[i] = 0;
        change = true;
      }
    }
    return change;
  }

  const KvldPyramid& image_a_;
  const KvldPyramid& image_b_;
  const Features& a_;
  const Features& b_;
  const std::vector<std::pair<int, int>>& matches_;
  const KvldOptions& options_;
  const int num_threads_;
  const int n_;
  const int prefix_length_;
  std::vector<MatchGeometry> geometry_;
  float range_a_ = 0.0f, range_b_ = 0.0f, min_dist_ = 0.0f;
  MatchGrid grid_a_, grid_b_;
  std::vector<std::vector<int>> candidates_;
  std::vector<std::uint8_t> truncated_;
  std::vector<std::vector<CacheEntry>> cache_;
  std::vector<std::uint8_t> valid_;
  std::vector<std::uint8_t> snapshot_;
  std::vector<int> count_;
  std::vector<double> vld_sum_;
  std::vector<double> score_;
  long long num_vlds_ = 0;
};

void CheckFeatures(const Features& f, const KvldPyramid& image,
                   const char* name, const char* image_name) {
  std::string error;
  if (!f.Check(&error)) {
    throw std::invalid_argument(std::string("kvld_filter: ") + name +
                                " is invalid: " + error);
  }
  const float max_x = static_cast<float>(image.width()) - 0.5f;
  const float max_y = static_cast<float>(image.height()) - 0.5f;
  for (int i = 0; i < f.size(); ++i) {
    const float x = f.xy[2 * i], y = f.xy[2 * i + 1];
    if (!(x >= -0.5f && x <= max_x && y >= -0.5f && y <= max_y)) {
      std::ostringstream msg;
      msg << "kvld_filter: " << name << " keypoint " << i << " at (" << x
          << ", " << y << ") lies outside " << image_name << " ("
          << image.width() << "x" << image.height()
          << "); expected x in [-0.5, W - 0.5] and y in [-0.5, H - 0.5]";
      throw std::invalid_argument(msg.str());
    }
    if (!(f.scale[i] > 0.0f)) {
      std::ostringstream msg;
      msg << "kvld_filter: " << name << " keypoint " << i << " has scale "
          << f.scale[i] << "; expected > 0";
      throw std::invalid_argument(msg.str());
    }
  }
}

}  // namespace

KvldPyramid::KvldPyramid(const ImageView<std::uint8_t>& image,
                         int num_threads) {
  if (image.data == nullptr || image.width <= 0 || image.height <= 0) {
    std::ostringstream msg;
    msg << "KvldPyramid: image must be non-empty (got " << image.height << "x"
        << image.width << (image.data == nullptr ? ", null data" : "") << ")";
    throw std::invalid_argument(msg.str());
  }
  if (image.channels != 1 && image.channels != 3 && image.channels != 4) {
    std::ostringstream msg;
    msg << "KvldPyramid: image must have 1, 3 or 4 channels (got "
        << image.channels << ")";
    throw std::invalid_argument(msg.str());
  }
  if (num_threads < 0) {
    throw std::invalid_argument("KvldPyramid: num_threads must be >= 0 (got " +
                                std::to_string(num_threads) + ")");
  }
  width_ = image.width;
  height_ = image.height;
  const int threads = ThreadCount(num_threads);
  std::vector<float> grey(static_cast<std::size_t>(width_) * height_);
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int y = 0; y < height_; ++y) {
    const std::uint8_t* row = image.data + y * image.row_stride;
    float* out = grey.data() + static_cast<std::size_t>(y) * width_;
    if (image.channels == 1) {
      for (int x = 0; x < width_; ++x) out[x] = row[x * image.col_stride];
    } else {
      const std::ptrdiff_t cs = image.channel_stride;
      for (int x = 0; x < width_; ++x) {
        const std::uint8_t* p = row + x * image.col_stride;
        out[x] = 0.114f * p[0] + 0.587f * p[cs] + 0.299f * p[2 * cs];
      }
    }
  }

  const double size = std::max(width_, height_);
  const int count = std::max(
      1, static_cast<int>(std::log(size / kBaseRadiusPx) / std::log(2.0)) + 1);
  levels_.resize(count);
  ComputeGradients(grey, width_, height_, threads, &levels_[0]);
  levels_[0].ratio = 1.0;

  // Level k averages boxes of sqrt(2)^k x sqrt(2)^k original pixels (the
  // reference's integral-image boxes). Level 1 is computed from level 0;
  // level k >= 2 is the 2 x 2 mean of level k - 2, whose boxes tile it
  // exactly.
  std::vector<std::vector<float>> images(count);
  images[0].swap(grey);
  for (int k = 1; k < count; ++k) {
    const double ratio = std::pow(kLevelStep, k);
    int w = static_cast<int>(width_ / ratio);
    int h = static_cast<int>(height_ / ratio);
    if (k >= 2) {  // Guards the rounding of int(W / ratio); never binds in
                   // exact arithmetic.
      w = std::min(w, levels_[k - 2].width / 2);
      h = std::min(h, levels_[k - 2].height / 2);
    }
    if (k == 1) {
      BoxDownsample(images[0], width_, height_, ratio, w, h, threads,
                    &images[1]);
    } else {
      HalveByTwo(images[k - 2], levels_[k - 2].width, w, h, threads,
                 &images[k]);
    }
    ComputeGradients(images[k], w, h, threads, &levels_[k]);
    levels_[k].ratio = ratio;
    if (k >= 2) std::vector<float>().swap(images[k - 2]);
  }
}

const KvldPyramid::Level& KvldPyramid::level(int index) const {
  if (index < 0 || index >= num_levels()) {
    throw std::out_of_range("KvldPyramid::level: index " +
                            std::to_string(index) + " not in [0, " +
                            std::to_string(num_levels()) + ")");
  }
  return levels_[index];
}

int KvldPyramid::LevelForRadius(double radius_px) const {
  if (!(radius_px > kBaseRadiusPx)) return 0;
  const int last = num_levels() - 1;
  double upper = kBaseRadiusPx * kLevelStep;
  int index = 0;
  while (radius_px > upper && index < last) {
    ++index;
    upper *= kLevelStep;
  }
  return index;
}

std::size_t KvldPyramid::memory_bytes() const {
  std::size_t bytes = 0;
  for (const Level& level : levels_) {
    bytes += (level.magnitude.capacity() + level.angle_bins.capacity()) *
             sizeof(float);
  }
  return bytes;
}

bool KvldOptions::Check(std::string* error) const {
  std::ostringstream msg;
  msg << "KvldOptions: ";
  if (!(inlier_rate > 0.0 && inlier_rate <= 1.0)) {
    msg << "inlier_rate must be in (0, 1] (got " << inlier_rate << ")";
  } else if (k < 1) {
    msg << "k must be >= 1 (got " << k << ")";
  } else if (!(vld_threshold > 0.0 && std::isfinite(vld_threshold))) {
    msg << "vld_threshold must be finite and > 0 (got " << vld_threshold << ")";
  } else if (!(geometric_threshold > 0.0 && std::isfinite(geometric_threshold))) {
    msg << "geometric_threshold must be finite and > 0 (got "
        << geometric_threshold << ")";
  } else if (!(min_dist_px >= 0.0 && std::isfinite(min_dist_px))) {
    msg << "min_dist_px must be finite and >= 0 (got " << min_dist_px << ")";
  } else if (k > 1000) {
    msg << "k must be at most 1000 (got " << k << ")";
  } else if (max_connection < k || max_connection > 10000) {
    msg << "max_connection must be >= k (got " << max_connection << " < " << k
        << ")";
  } else if (!(max_contrast > 0.0 && std::isfinite(max_contrast))) {
    msg << "max_contrast must be finite and > 0 (got " << max_contrast << ")";
  } else if (!(rescore_fraction >= 0.0 && rescore_fraction <= 1.0)) {
    msg << "rescore_fraction must be in [0, 1] (got " << rescore_fraction << ")";
  } else if (!(rescore_mean >= 0.0 && std::isfinite(rescore_mean))) {
    msg << "rescore_mean must be finite and >= 0 (got " << rescore_mean << ")";
  } else if (max_retries < 0 || max_retries > 30) {
    msg << "max_retries must be in [0, 30] (got " << max_retries << ")";
  } else if (num_threads < 0 || num_threads > kMaxThreads) {
    msg << "num_threads must be in [0, " << kMaxThreads << "] (got " << num_threads << ")";
  } else {
    return true;
  }
  if (error != nullptr) *error = msg.str();
  return false;
}

int KvldResult::num_kept() const {
  return static_cast<int>(std::count(kept.begin(), kept.end(), 1));
}

KvldResult KvldFilter(const KvldPyramid& image_a, const KvldPyramid& image_b,
                      const Features& a, const Features& b,
                      const std::vector<std::pair<int, int>>& matches,
                      const KvldOptions& options) {
  std::string error;
  if (!options.Check(&error)) {
    throw std::invalid_argument("kvld_filter: options: " + error);
  }
  CheckFeatures(a, image_a, "a", "image_a");
  CheckFeatures(b, image_b, "b", "image_b");
  for (std::size_t m = 0; m < matches.size(); ++m) {
    const auto& [ia, ib] = matches[m];
    if (ia < 0 || ia >= a.size() || ib < 0 || ib >= b.size()) {
      std::ostringstream msg;
      msg << "kvld_filter: matches[" << m << "] = (" << ia << ", " << ib
          << ") is out of range; expected indices in [0, " << a.size()
          << ") x [0, " << b.size() << ")";
      throw std::invalid_argument(msg.str());
    }
  }
  if (matches.size() > static_cast<std::size_t>(
                           std::numeric_limits<std::int32_t>::max())) {
    throw std::invalid_argument("kvld_filter: too many matches");
  }

  KvldResult result;
  result.inlier_rate_used = options.inlier_rate;
  result.k_used = options.k;
  if (matches.empty()) return result;

  KvldGraph graph(image_a, image_b, a, b, matches, options);
  double rate = options.inlier_rate;
  int k = options.k;
  for (int pass = 0;; ++pass) {
    graph.RunPass(rate, k);
    result.passes = pass + 1;
    result.inlier_rate_used = rate;
    result.k_used = k;
    const double kept_fraction =
        static_cast<double>(graph.num_valid()) / matches.size();
    if (!options.retry || pass >= options.max_retries || kept_fraction >= rate) {
      break;
    }
    rate /= 2.0;
    k = std::min(options.k, 2);
  }
  graph.WriteResult(&result);
  return result;
}

VirtualLineDescriptor ComputeVld(const KvldPyramid& pyramid, double from_x,
                                 double from_y, double to_x, double to_y) {
  VirtualLineDescriptor vld;
  const float o = kReferencePixelOffset;
  ComputeVldReferenceFrame(pyramid, static_cast<float>(from_x) + o,
                           static_cast<float>(from_y) + o,
                           static_cast<float>(to_x) + o,
                           static_cast<float>(to_y) + o, &vld);
  return vld;
}

double VldDistance(const VirtualLineDescriptor& v1,
                   const VirtualLineDescriptor& v2, double max_contrast) {
  return VldDistanceImpl(v1, v2, max_contrast);
}

double KvldGeometricError(const Features& a, const Features& b,
                          std::pair<int, int> m1, std::pair<int, int> m2) {
  const auto in_range = [&](std::pair<int, int> m) {
    return m.first >= 0 && m.first < a.size() && m.second >= 0 &&
           m.second < b.size() &&
           static_cast<int>(a.xy.size()) >= 2 * a.size() &&
           static_cast<int>(b.xy.size()) >= 2 * b.size() &&
           static_cast<int>(a.orientation_rad.size()) >= a.size() &&
           static_cast<int>(b.orientation_rad.size()) >= b.size();
  };
  if (!in_range(m1) || !in_range(m2)) {
    throw std::invalid_argument(
        "kvld_geometric_error: match index out of range or features "
        "inconsistent");
  }
  const float e = RelativeGeometricError(
      MakeMatchGeometry(a, b, m1.first, m1.second),
      MakeMatchGeometry(a, b, m2.first, m2.second));
  return std::isnan(e) ? std::numeric_limits<double>::infinity() : e;
}

}  // namespace gsvloc
