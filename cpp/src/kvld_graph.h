// K-VLD's consistency graph: the passes of KvldFilter on validated input.
// Internal: not part of the public headers.
#ifndef GSVLOC_SRC_KVLD_GRAPH_H_
#define GSVLOC_SRC_KVLD_GRAPH_H_

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

#include "gsvloc/features.h"
#include "gsvloc/kvld.h"

namespace gsvloc {
namespace internal {

// What the geometric check needs of one match.
struct MatchGeometry {
  float ax, ay;  // Keypoint in image a.
  float bx, by;  // Keypoint in image b.
  // Scale ratio (b / a) times cos and sin of the orientation difference
  // (b - a): maps a vector of image a into image b.
  float sc, ss;
};

MatchGeometry MakeMatchGeometry(const Features& a, const Features& b, int ia,
                                int ib);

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

// Runs the filter passes (KvldOptions::retry) of the graph filter on input
// that KvldFilter has checked, with at least one match, and writes kept,
// consistent_neighbours, score, passes, inlier_rate_used, k_used and
// num_vlds of *result.
void RunKvldPasses(const KvldPyramid& image_a, const KvldPyramid& image_b,
                   const Features& a, const Features& b,
                   const std::vector<std::pair<int, int>>& matches,
                   const KvldOptions& options, KvldResult* result);

}  // namespace internal
}  // namespace gsvloc

#endif  // GSVLOC_SRC_KVLD_GRAPH_H_
