// K-VLD: filtering putative feature matches with virtual line descriptors and
// a semi-local consistency graph (Z. Liu and R. Marlet, "Virtual line
// descriptor and semi-local graph matching method for reliable feature
// correspondence", BMVC 2012). The behaviour follows the public reference
// implementations (Zhe Liu's original and openMVG's port) as summarised in
// shared/KVLD-NOTES.md; the differences are listed at KvldFilter.
//
// Convention: keypoints are those of features.h: OpenCV pixel coordinates
// (pixel centres at integers, x right, y down), `scale` = KeyPoint::size / 2
// in pixels, `orientation_rad` = KeyPoint::angle in radians. The reference
// samples its gradient images at integer pixel indices but receives OpenCV
// keypoints as pt + 0.5 (its converter's half-pixel convention); the VLD
// sampling here adds that 0.5 internally so that descriptors equal the
// reference's. Grey values are on the 0..255 scale: the VLD contrast limit
// (300) depends on that scale.
//
// The stage has three parts: the gradient pyramid (kvld_pyramid.h), the
// virtual line descriptor (vld.h) and the consistency graph that filters the
// matches (KvldFilter below; cpp/src/kvld_graph.cc). This header includes the
// other two.
#ifndef GSVLOC_KVLD_H_
#define GSVLOC_KVLD_H_

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "gsvloc/features.h"
#include "gsvloc/kvld_pyramid.h"
#include "gsvloc/vld.h"

namespace gsvloc {

struct KvldOptions {
  // Expected (minimum) inlier rate, in (0, 1]. Sets the neighbourhood range
  // of each image R = sqrt(3 W H / (pi * rate * n)), px, with
  // n = min(number of keypoints of that image, number of matches): a disk of
  // radius R then holds about 3 inliers at this rate.
  double inlier_rate = 0.04;
  // A match needs at least this many gvld-consistent neighbours (>= 1).
  int k = 3;
  // Two matches are VLD-consistent when their VLD distance is below this
  // (the distance is about 0..2; 128 marks a rejected VLD).
  double vld_threshold = 0.35;
  // Two matches are geometrically consistent when their relative geometric
  // error is below this (unitless: error / vector length).
  double geometric_threshold = 0.5;
  // Two matches are neighbours only if their keypoints are more than this
  // far apart in both images, px.
  double min_dist_px = 10.0;
  // At most this many gvld-consistent neighbours are counted per match (the
  // nearest ones, see KvldFilter); >= k.
  int max_connection = 20;
  // Count every match's consistent neighbours up to max_connection, as the
  // reference reports them (2 to 4 times the VLDs on the test pairs). Off, a match's
  // neighbours are counted only as far as the decisions need: up to k, and
  // for matches that share a point up to where their comparison is settled.
  // The kept set is the same either way.
  bool count_all_neighbours = false;
  // A VLD whose contrast is above this, or <= 0, is rejected (distance 128).
  // Contrast is in grey levels per level pixel of segment length.
  double max_contrast = 300.0;
  // Re-scoring: a match is dropped when fewer than rescore_fraction of its
  // neighbours have a geometric error under geometric_threshold AND its mean
  // geometric error over them exceeds rescore_mean (unitless).
  double rescore_fraction = 0.3;
  double rescore_mean = 1.2;
  // Gate VLDs by geometric consistency and re-score by geometry (the
  // reference's `geometry` flag). Off: purely photometric.
  bool geometric_verification = true;
  // Resolve matches that share a point (the reference's `uniqueMatch`).
  bool unique_match = true;
  // The reference sample's rerun rule: while the kept fraction is below the
  // pass's inlier rate, run the filter again from scratch with the rate
  // halved and K = min(k, 2), at most max_retries more times. The
  // reference's loop (`it_num < 5`) calls the filter at most 5 times in all,
  // i.e. 4 reruns, hence the default.
  bool retry = true;
  int max_retries = 4;
  // A feature of either image takes part in at most this many matches, its
  // first ones in input order; its later matches are not kept. The graph's
  // cost grows with the square of the matches a point shares (1,600 matches
  // among 40 x 40 points take 1 s, 6,400 among 80 x 80 took minutes), while
  // a ratio-tested or cross-checked matcher gives one or two per feature.
  int max_matches_per_feature = 16;
  // Worker threads for the VLDs and the graph steps; 0 uses the OpenMP
  // default (OMP_NUM_THREADS). Results do not depend on it.
  int num_threads = 0;

  // True when every field is in the range its comment gives (and finite).
  bool Check(std::string* error) const;
};

struct KvldResult {
  // Per input match, 1 when kept.
  std::vector<std::uint8_t> kept;
  // Per input match, its gvld-consistent neighbours counted at the last graph
  // iteration of the last pass that it took part in (for a kept match, among
  // the kept matches): min(max_connection, all) with count_all_neighbours;
  // otherwise min(k_used, all), or more (up to max_connection) for a match
  // that shares a point with another.
  std::vector<int> consistent_neighbours;
  // Per input match: for a kept match, the reference's score, its mean
  // relative geometric error over all its kept neighbours (within range, not
  // capped); with geometric_verification off, its mean VLD distance over the
  // counted neighbours. NaN for a removed match.
  std::vector<double> score;
  int passes = 0;                // Filter passes run (1 + reruns); 0 if no matches.
  double inlier_rate_used = 0.0; // Inlier rate of the last pass.
  int k_used = 0;                // K of the last pass.
  int num_vlds = 0;              // Match pairs whose VLD distance was computed.
  int num_kept() const;
};

// Filters `matches` (index into a, index into b) between two images given
// by their pyramids. Deterministic, and independent of options.num_threads.
// (The VLD and gradient kernels have an AVX2 build chosen at run time; it may
// round differently in the last bits from the baseline x86-64 build.)
//
// The rules (KVLD-NOTES.md):
//  - Neighbours of a match: the other matches whose keypoints are more than
//    min_dist_px apart in both images and less than R apart in at least one.
//  - gvld-consistent: relative geometric error < geometric_threshold (the
//    smaller of the errors predicted from either match's rotation and scale)
//    and VLD distance < vld_threshold. The VLD of a pair of matches goes
//    from the lower-indexed match's keypoint to the other's, in each image;
//    each pair's distance is computed at most once per call and cached.
//  - Graph pruning, repeated until nothing changes: count each match's
//    gvld-consistent neighbours (at most max_connection) and drop those
//    under K; resolve matches sharing a point; re-score by geometry.
//  - Passes: see KvldOptions::retry.
// Differences from the reference, by design:
//  - A match's count is min(max_connection, its gvld-consistent valid
//    neighbours), and the neighbours counted (whose VLD distances are summed
//    for tie-breaks) are its nearest, by the sum of the keypoint distances
//    in the two images, ties by index. The reference counts them in
//    match-index order and adds the counts of lower-indexed matches whose
//    scan reached it before they had max_connection, so its count depends
//    on the order of the matches and may exceed max_connection. Here the
//    count is a property of the match, and the matches are processed in
//    parallel.
//  - VLDs are computed only as far as the decisions need them (see
//    KvldOptions::count_all_neighbours); each pair's distance at most once.
//    Memory is O(matches * max_connection) plus the pairs computed, never a
//    dense matrix.
//  - Conflicts (shared point): two matches conflict when they share a
//    keypoint index, or share coordinates in exactly one image (matches that
//    duplicate each other in both images, such as SIFT's multi-orientation
//    keypoints, do not conflict), as in the reference. They are resolved in
//    match-index order; the loser, the one with fewer consistent neighbours
//    or on a tie the larger summed VLD distance, is removed, and a match
//    removed in this step no longer removes others (in the reference it
//    still does until the end of its row).
//  - Descriptor distances use floating-point abs; with g++ the original
//    resolves abs() on doubles to the integer abs, which zeroes the
//    descriptor term.
//
// Throws std::invalid_argument, naming the argument, when options fail
// Check, a or b fail Features::Check or hold a non-positive scale, a keypoint
// lies outside its image ([-0.5, W - 0.5] x [-0.5, H - 0.5]), or a match
// index is out of range. No matches gives an empty result.
KvldResult KvldFilter(const KvldPyramid& image_a, const KvldPyramid& image_b,
                      const Features& a, const Features& b,
                      const std::vector<std::pair<int, int>>& matches,
                      const KvldOptions& options);

// ---- Building blocks, exposed for tests and diagnostics ---------------------


// Relative geometric error of two matches (index into a, index into b): the
// vector between their points in a, rotated by a match's orientation
// difference and scaled by its scale ratio, is compared with the vector
// between their points in b; error / min(predicted length, length in b),
// the smaller over the two matches. Unitless; symmetric in m1 and m2.
double KvldGeometricError(const Features& a, const Features& b,
                          std::pair<int, int> m1, std::pair<int, int> m2);

}  // namespace gsvloc

#endif  // GSVLOC_KVLD_H_
