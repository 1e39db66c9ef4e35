#include "gsvloc/kvld_pyramid.h"

#include "kvld_internal.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

namespace gsvloc {
namespace {

using internal::AngleBins;
using internal::kBaseRadiusPx;
using internal::kLevelStep;
using internal::ThreadCount;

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

}  // namespace gsvloc
