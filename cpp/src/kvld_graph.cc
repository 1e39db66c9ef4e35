#include "kvld_graph.h"

#include "gsvloc/interrupt.h"
#include "kvld_internal.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

namespace gsvloc {
namespace internal {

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

namespace {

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
      ThrowIfInterrupted("kvld_filter");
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
      ThrowIfInterrupted("kvld_filter");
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

}  // namespace

void RunKvldPasses(const KvldPyramid& image_a, const KvldPyramid& image_b,
                   const Features& a, const Features& b,
                   const std::vector<std::pair<int, int>>& matches,
                   const KvldOptions& options, KvldResult* result) {
  KvldGraph graph(image_a, image_b, a, b, matches, options);
  double rate = options.inlier_rate;
  int k = options.k;
  for (int pass = 0;; ++pass) {
    graph.RunPass(rate, k);
    result->passes = pass + 1;
    result->inlier_rate_used = rate;
    result->k_used = k;
    const double kept_fraction =
        static_cast<double>(graph.num_valid()) / matches.size();
    if (!options.retry || pass >= options.max_retries || kept_fraction >= rate) {
      break;
    }
    rate /= 2.0;
    k = std::min(options.k, 2);
  }
  graph.WriteResult(result);
}

}  // namespace internal
}  // namespace gsvloc
