// The gradient pyramid that K-VLD samples (see kvld.h for the conventions).
#ifndef GSVLOC_KVLD_PYRAMID_H_
#define GSVLOC_KVLD_PYRAMID_H_

#include <cstddef>
#include <cstdint>
#include <vector>

#include "gsvloc/image.h"

namespace gsvloc {

// The gradient pyramid of one image that K-VLD samples, built once and reused
// (a panorama view is matched against many frames). Level 0 is the grey image
// itself; level k >= 1 is the image box-filtered and subsampled by
// ratio = sqrt(2)^k: pixel (i, j) is the exact mean over
// [i, i + 1) x [j, j + 1) * ratio (the reference's integral-image boxes),
// int(W / ratio) x int(H / ratio) pixels. Level 1 is computed separably from
// level 0 and level k >= 2 as 2 x 2 means of level k - 2. Every level stores
// central-difference gradients.
// The number of levels is int(log2(max(W, H) / 5)) + 1, at least 1.
// Immutable after construction, so one pyramid may serve many threads.
class KvldPyramid {
 public:
  struct Level {
    int width = 0;
    int height = 0;
    double ratio = 1.0;  // Original pixels per level pixel, sqrt(2)^k.
    // Gradient norm hypot(I(x+1)-I(x-1), I(y+1)-I(y-1)), grey levels;
    // 0 on the one-pixel border. Row-major, width * height.
    std::vector<float> magnitude;
    // Gradient direction atan2(gy, gx) in units of 2 pi / 24 (15 deg), in
    // [0, 24); 0 where the gradient is zero. Row-major, width * height.
    std::vector<float> angle_bins;
  };

  // Converts 1-, 3- or 4-channel uint8 (BGR order for 3 and 4; alpha is
  // ignored) to grey as 0.114 B + 0.587 G + 0.299 R, without rounding and on
  // the 0..255 scale. num_threads: 0 uses the OpenMP default. Throws
  // std::invalid_argument on a null or empty view or a channel count not in
  // {1, 3, 4}.
  explicit KvldPyramid(const ImageView<std::uint8_t>& image,
                       int num_threads = 0);

  int width() const { return width_; }
  int height() const { return height_; }
  int num_levels() const { return static_cast<int>(levels_.size()); }
  // Throws std::out_of_range when index is not in [0, num_levels()).
  const Level& level(int index) const;
  // The level on which a disk of radius_px (original pixels) is sampled, as
  // in the reference: 0 up to 5 px, then the level k whose radius range
  // (5 sqrt(2)^k, 5 sqrt(2)^(k+1)] holds it, capped at the coarsest level.
  // The disk radius on its level is thus 2 to 7.07 px (more only for
  // segments too long for the coarsest level).
  int LevelForRadius(double radius_px) const;
  // Bytes held by the gradient images.
  std::size_t memory_bytes() const;

 private:
  int width_ = 0;
  int height_ = 0;
  std::vector<Level> levels_;
};

}  // namespace gsvloc

#endif  // GSVLOC_KVLD_PYRAMID_H_
