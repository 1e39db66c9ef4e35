// SIFT keypoints and descriptors, and FLANN ratio matching.
//
// Convention: keypoint positions are OpenCV pixel coordinates (pixel centres
// at integers, x right, y down). `scale` is the SIFT scale, half of OpenCV's
// KeyPoint::size, in pixels. `orientation_rad` is OpenCV's KeyPoint::angle in
// radians: measured from the image x axis towards y (clockwise on screen),
// in [0, 2 pi). Descriptors are float32, N x 128, row-major.
#ifndef GSVLOC_FEATURES_H_
#define GSVLOC_FEATURES_H_

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "gsvloc/image.h"

namespace gsvloc {

struct Features {
  std::vector<float> xy;               // 2N: x0, y0, x1, y1, ...
  std::vector<float> scale;            // N, pixels (KeyPoint::size / 2)
  std::vector<float> orientation_rad;  // N, radians
  std::vector<float> response;         // N, detector response
  std::vector<float> descriptors;      // 128 N, row-major

  static constexpr int kDescriptorSize = 128;
  int size() const { return static_cast<int>(scale.size()); }
  // True when every array has the length size() implies and values are finite.
  bool Check(std::string* error) const;

  // A self-describing little-endian byte string (magic, version, count,
  // arrays) for the panorama store's feature cache, and its inverse, which
  // throws std::invalid_argument on a truncated or foreign buffer.
  std::string Serialize() const;
  static Features Deserialize(const std::string& bytes);
};

struct SiftOptions {
  int max_features = 4000;          // Keep the strongest this many; 0 keeps all.
  int num_octave_layers = 3;        // Layers per octave (Lowe: 3).
  double contrast_threshold = 0.04; // On the DoG, images scaled to [0, 1] (Lowe).
  double edge_threshold = 10.0;     // Principal-curvature ratio limit (Lowe).
  double sigma = 1.6;               // Base blur of octave 0, pixels.
  // RootSIFT (Arandjelovic & Zisserman, CVPR 2012): each descriptor is
  // L1-normalised and square-rooted, so that L2 matching compares them with
  // the Hellinger kernel. Descriptors are then unit-norm.
  bool root_sift = false;
  // 1: the whole image in one pass, OpenCV's keypoints exactly. More (0: the
  // OpenMP default): the image is cut into that many strips across its longer
  // side, each run in its own thread and reading tile_overlap_px beyond its
  // own part; a keypoint comes from the strip it lies in. Keypoints within
  // about their descriptor's radius of a cut can differ from the one pass'.
  // Either way OpenCV's own parallel loops (its pyramid and extrema search)
  // run inside each pass, over the cores OpenCV sees.
  int num_threads = 1;
  int tile_overlap_px = 96;
  // OpenCV's SIFT always doubles the image first (first octave -1).
  bool Check(std::string* error) const;
};

// SIFT (OpenCV) on an 8-bit grey, BGR or BGRA image (converted to grey).
// Deterministic. Throws std::invalid_argument on an empty image or a bad
// channel count.
Features ExtractFeatures(const ImageView<std::uint8_t>& image,
                         const SiftOptions& options);

struct MatchOptions {
  double ratio = 0.8;       // Lowe's ratio: best / second best distance.
  bool cross_check = false; // Keep only mutual best matches.
  int num_trees = 4;        // FLANN randomised kd-trees.
  int checks = 128;         // FLANN leaves visited per query (accuracy).
  int seed = 0;             // Seeds FLANN's tree randomisation.
  int num_threads = 0;      // 0 uses the OpenMP default.
  bool Check(std::string* error) const;
};

struct Matches {
  std::vector<std::pair<int, int>> indices;  // (index into a, index into b)
  std::vector<float> distances;              // L2 descriptor distance
  int size() const { return static_cast<int>(indices.size()); }
};

// One feature set with the FLANN kd-tree forests that matching searches in
// it, built on first use and then kept: a set matched many times (a frame
// against several panoramas' views, a cached view against many frames) pays
// for its forest once. A forest depends only on its number of trees and its
// seed, so MatchOptions that differ in either get a forest each; the matches
// are bit for bit those of MatchFeatures on the bare features. Thread-safe:
// any number of threads may match against one index at once (a forest is
// built by the first that asks for it while the others wait).
class MatchIndex {
 public:
  explicit MatchIndex(Features features);
  ~MatchIndex();
  MatchIndex(MatchIndex&&) noexcept;
  MatchIndex& operator=(MatchIndex&&) noexcept;

  const Features& features() const;
  int size() const { return features().size(); }
  // How many forests were built so far (one per num_trees and seed asked for).
  int num_forests() const;

  struct Impl;
  // For MatchFeatures: the forest of (num_trees, seed), built if needed.
  const Impl& impl() const { return *impl_; }

 private:
  std::unique_ptr<Impl> impl_;
};

// Matches each feature of a to its nearest neighbour in b with a FLANN
// kd-tree forest and Lowe's ratio test; optionally cross-checked (which also
// searches a forest of a). Results are sorted by index into a and are
// deterministic for a given seed. The MatchIndex form reuses the forests the
// indices already hold.
Matches MatchFeatures(const Features& a, const Features& b,
                      const MatchOptions& options);
Matches MatchFeatures(const MatchIndex& a, const MatchIndex& b,
                      const MatchOptions& options);

}  // namespace gsvloc

#endif  // GSVLOC_FEATURES_H_
