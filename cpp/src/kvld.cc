#include "gsvloc/kvld.h"

#include "kvld_graph.h"
#include "gsvloc/threads.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

namespace gsvloc {
namespace {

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
  } else if (max_matches_per_feature < 1) {
    msg << "max_matches_per_feature must be >= 1 (got " << max_matches_per_feature << ")";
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

  // Each feature's first max_matches_per_feature matches go to the graph.
  std::vector<int> uses_a(a.size(), 0), uses_b(b.size(), 0);
  std::vector<int> taken;  // indices into matches
  taken.reserve(matches.size());
  for (std::size_t m = 0; m < matches.size(); ++m) {
    const auto& [ia, ib] = matches[m];
    if (uses_a[ia] < options.max_matches_per_feature && uses_b[ib] < options.max_matches_per_feature) {
      ++uses_a[ia];
      ++uses_b[ib];
      taken.push_back(static_cast<int>(m));
    }
  }
  if (taken.size() == matches.size()) {
    internal::RunKvldPasses(image_a, image_b, a, b, matches, options, &result);
    return result;
  }
  std::vector<std::pair<int, int>> subset(taken.size());
  for (std::size_t t = 0; t < taken.size(); ++t) subset[t] = matches[taken[t]];
  KvldResult part;
  internal::RunKvldPasses(image_a, image_b, a, b, subset, options, &part);
  result = part;
  result.kept.assign(matches.size(), 0);
  result.consistent_neighbours.assign(matches.size(), 0);
  result.score.assign(matches.size(), std::numeric_limits<double>::quiet_NaN());
  for (std::size_t t = 0; t < taken.size(); ++t) {
    result.kept[taken[t]] = part.kept[t];
    result.consistent_neighbours[taken[t]] = part.consistent_neighbours[t];
    result.score[taken[t]] = part.score[t];
  }
  return result;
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
  const float e = internal::RelativeGeometricError(
      internal::MakeMatchGeometry(a, b, m1.first, m1.second),
      internal::MakeMatchGeometry(a, b, m2.first, m2.second));
  return std::isnan(e) ? std::numeric_limits<double>::infinity() : e;
}

}  // namespace gsvloc
