#include "gsvloc/features.h"
#include "gsvloc/threads.h"

#include "flann_version.h"  // Stops the build unless FLANN is 1.9.

#include <flann/flann.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <exception>
#include <map>
#include <memory>
#include <mutex>
#include <numeric>
#include <random>
#include <sstream>
#include <stdexcept>
#include <thread>
#include <tuple>

#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

namespace gsvloc {

// FLANN's L2 under its own name, so that the kd-tree forest built for it can
// be seeded (below) without changing FLANN for anyone else.
struct SeededL2 : flann::L2<float> {};

namespace {
// Seed of the next forest built on this thread (set under FlannMutex()).
thread_local unsigned int flann_forest_seed = 0;
}  // namespace

}  // namespace gsvloc

// FLANN 1.9 shuffles the points of each randomised kd-tree with
// std::random_device, so its forests differ from run to run. This
// specialisation builds the same forest with the shuffle drawn from a seeded
// generator; the split choices already draw from std::rand, which
// flann::seed_random seeds. Its body follows FLANN 1.9's and uses that
// version's private fields: flann_version.h and cmake/FlannVersion.cmake stop
// the build on any other version.
template <>
void flann::KDTreeIndex<gsvloc::SeededL2>::buildIndexImpl() {
  std::vector<int> ind(size_);
  std::iota(ind.begin(), ind.end(), 0);
  mean_ = new DistanceType[veclen_];
  var_ = new DistanceType[veclen_];
  tree_roots_.resize(trees_);
  std::mt19937 generator(gsvloc::flann_forest_seed);
  for (int i = 0; i < trees_; i++) {
    std::shuffle(ind.begin(), ind.end(), generator);
    tree_roots_[i] = divideTree(&ind[0], int(size_));
  }
  delete[] mean_;
  delete[] var_;
}

namespace gsvloc {
namespace {

constexpr char kMagic[4] = {'G', 'S', 'V', 'F'};
constexpr std::uint32_t kFormatVersion = 1;

bool Fail(std::string* error, const std::string& message) {
  if (error != nullptr) *error = message;
  return false;
}

template <typename T>
void Append(std::string* out, const T& value) {
  out->append(reinterpret_cast<const char*>(&value), sizeof(T));
}

void AppendFloats(std::string* out, const std::vector<float>& values) {
  out->append(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(float));
}

// Grey 8-bit cv::Mat of an image view (copied when the layout needs it).
cv::Mat GreyMat(const ImageView<std::uint8_t>& image) {
  if (image.data == nullptr || image.width <= 0 || image.height <= 0) {
    std::ostringstream msg;
    msg << "extract_features: image must be non-empty (got " << image.height << "x" << image.width << ")";
    throw std::invalid_argument(msg.str());
  }
  if (image.channels != 1 && image.channels != 3 && image.channels != 4) {
    std::ostringstream msg;
    msg << "extract_features: image must have 1, 3 or 4 channels (got " << image.channels << ")";
    throw std::invalid_argument(msg.str());
  }
  cv::Mat packed(image.height, image.width, CV_8UC(image.channels));
  for (int y = 0; y < image.height; ++y) {
    std::uint8_t* row = packed.ptr<std::uint8_t>(y);
    for (int x = 0; x < image.width; ++x) {
      for (int c = 0; c < image.channels; ++c) {
        row[x * image.channels + c] =
            image.data[y * image.row_stride + x * image.col_stride + c * image.channel_stride];
      }
    }
  }
  if (image.channels == 1) return packed;
  cv::Mat grey;
  cv::cvtColor(packed, grey, image.channels == 3 ? cv::COLOR_BGR2GRAY : cv::COLOR_BGRA2GRAY);
  return grey;
}

// FLANN's split choices draw from the process-wide std::rand: serialise
// seeding and building so that a seed always gives the same trees.
std::mutex& FlannMutex() {
  static std::mutex mutex;
  return mutex;
}

}  // namespace

struct MatchIndex::Impl {
  Features owned;            // a MatchIndex's own copy of its features
  const Features* features;  // &owned, or the caller's for a call on bare features
  mutable std::mutex mutex;  // guards forests
  mutable std::map<std::pair<int, int>, std::unique_ptr<flann::Index<SeededL2>>> forests;

  explicit Impl(Features f) : owned(std::move(f)), features(&owned) {}
  explicit Impl(const Features* borrowed) : features(borrowed) {}

  // The forest of (num_trees, seed) over the features (which must not be
  // empty), built on first use. References stay valid: forests only grow.
  const flann::Index<SeededL2>& Forest(int num_trees, int seed) const {
    std::lock_guard<std::mutex> lock(mutex);
    auto& forest = forests[{num_trees, seed}];
    if (forest == nullptr) {
      flann::Matrix<float> data(const_cast<float*>(features->descriptors.data()), features->size(),
                                Features::kDescriptorSize);
      auto built = std::make_unique<flann::Index<SeededL2>>(data, flann::KDTreeIndexParams(num_trees));
      {
        std::lock_guard<std::mutex> flann_lock(FlannMutex());
        flann::seed_random(static_cast<unsigned int>(seed));
        flann_forest_seed = static_cast<unsigned int>(seed);
        built->buildIndex();
      }
      forest = std::move(built);
    }
    return *forest;
  }
};

namespace {

// The two nearest neighbours in `base` of each query descriptor (rows of
// `queries`, or only the rows listed in `rows` when it is not null; results
// are then in the order of `rows`).
void Knn2(const MatchIndex::Impl& base_index, const Features& queries, const MatchOptions& options,
          std::vector<int>* first, std::vector<int>* second, std::vector<float>* d1_sq,
          std::vector<float>* d2_sq, const std::vector<int>* rows = nullptr) {
  const Features& base = *base_index.features;
  std::vector<float> gathered;
  const float* query_data = queries.descriptors.data();
  if (rows != nullptr) {
    gathered.resize(rows->size() * Features::kDescriptorSize);
    for (size_t r = 0; r < rows->size(); ++r) {
      std::memcpy(&gathered[r * Features::kDescriptorSize],
                  &queries.descriptors[static_cast<size_t>((*rows)[r]) * Features::kDescriptorSize],
                  Features::kDescriptorSize * sizeof(float));
    }
    query_data = gathered.data();
  }
  const int nq = rows != nullptr ? static_cast<int>(rows->size()) : queries.size();
  const int k = std::min(2, base.size());
  first->assign(nq, -1);
  second->assign(nq, -1);
  d1_sq->assign(nq, INFINITY);
  d2_sq->assign(nq, INFINITY);
  if (nq == 0 || k == 0) return;
  flann::Matrix<float> query(const_cast<float*>(query_data), nq, Features::kDescriptorSize);
  std::vector<int> indices(static_cast<size_t>(nq) * k);
  std::vector<float> dists(static_cast<size_t>(nq) * k);
  flann::Matrix<int> index_m(indices.data(), nq, k);
  flann::Matrix<float> dist_m(dists.data(), nq, k);
  const flann::Index<SeededL2>& forest = base_index.Forest(options.num_trees, options.seed);
  flann::SearchParams params(options.checks);
  params.cores = ResolveThreads(options.num_threads);
  // knnSearch only reads the forest (FLANN's own OpenMP loop shares it between threads).
  const_cast<flann::Index<SeededL2>&>(forest).knnSearch(query, index_m, dist_m, k, params);
  for (int i = 0; i < nq; ++i) {
    (*first)[i] = indices[static_cast<size_t>(i) * k];
    (*d1_sq)[i] = dists[static_cast<size_t>(i) * k];
    if (k == 2) {
      (*second)[i] = indices[static_cast<size_t>(i) * k + 1];
      (*d2_sq)[i] = dists[static_cast<size_t>(i) * k + 1];
    }
  }
}

void CheckMatchInput(const Features& f, const char* name) {
  std::string error;
  if (!f.Check(&error)) {
    throw std::invalid_argument(std::string("match_features: ") + name + ": " + error);
  }
}

}  // namespace

bool Features::Check(std::string* error) const {
  const size_t n = scale.size();
  if (xy.size() != 2 * n || orientation_rad.size() != n || response.size() != n ||
      descriptors.size() != kDescriptorSize * n) {
    std::ostringstream msg;
    msg << "arrays disagree on the number of features (xy " << xy.size() << " values, scale " << n
        << ", orientation_rad " << orientation_rad.size() << ", response " << response.size()
        << ", descriptors " << descriptors.size() << " values)";
    return Fail(error, msg.str());
  }
  const auto finite = [](const std::vector<float>& v) {
    return std::all_of(v.begin(), v.end(), [](float x) { return std::isfinite(x); });
  };
  if (!finite(xy) || !finite(scale) || !finite(orientation_rad) || !finite(response) ||
      !finite(descriptors)) {
    return Fail(error, "features must be finite");
  }
  if (std::any_of(scale.begin(), scale.end(), [](float s) { return s <= 0.0f; })) {
    return Fail(error, "scales must be positive");
  }
  return true;
}

std::string Features::Serialize() const {
  std::string error;
  if (!Check(&error)) throw std::invalid_argument("Features.serialize: " + error);
  std::string out;
  out.append(kMagic, 4);
  Append(&out, kFormatVersion);
  Append(&out, static_cast<std::uint32_t>(size()));
  for (const auto* v : {&xy, &scale, &orientation_rad, &response, &descriptors}) AppendFloats(&out, *v);
  return out;
}

Features Features::Deserialize(const std::string& bytes) {
  const auto fail = [](const std::string& why) {
    throw std::invalid_argument("Features.deserialize: " + why);
  };
  if (bytes.size() < 12 || std::memcmp(bytes.data(), kMagic, 4) != 0) {
    fail("not a gsvloc feature buffer");
  }
  std::uint32_t version, count;
  std::memcpy(&version, bytes.data() + 4, 4);
  std::memcpy(&count, bytes.data() + 8, 4);
  if (version != kFormatVersion) {
    std::ostringstream msg;
    msg << "format version " << version << " is not " << kFormatVersion;
    fail(msg.str());
  }
  const size_t n = count;
  const size_t floats = n * (2 + 1 + 1 + 1 + kDescriptorSize);
  if (bytes.size() != 12 + floats * sizeof(float)) {
    std::ostringstream msg;
    msg << "expected " << 12 + floats * sizeof(float) << " bytes for " << n << " features (got "
        << bytes.size() << ")";
    fail(msg.str());
  }
  Features f;
  const char* p = bytes.data() + 12;
  for (auto [v, len] : {std::make_pair(&f.xy, 2 * n), std::make_pair(&f.scale, n),
                        std::make_pair(&f.orientation_rad, n), std::make_pair(&f.response, n),
                        std::make_pair(&f.descriptors, kDescriptorSize * n)}) {
    v->resize(len);
    if (len > 0) std::memcpy(v->data(), p, len * sizeof(float));  // an empty vector's data() may be null
    p += len * sizeof(float);
  }
  std::string error;
  if (!f.Check(&error)) fail(error);
  return f;
}

bool SiftOptions::Check(std::string* error) const {
  if (max_features < 0) return Fail(error, "max_features must be >= 0");
  if (num_octave_layers < 1 || num_octave_layers > 12) return Fail(error, "num_octave_layers must be in [1, 12]");
  if (!std::isfinite(contrast_threshold) || contrast_threshold < 0) {
    return Fail(error, "contrast_threshold must be finite and >= 0");
  }
  // OpenCV computes in float: a threshold past 1e6 passes every edge, a sigma below 0.1 px
  // underflows its pyramid's blur kernels (and is finer than any image's own blur).
  if (!std::isfinite(edge_threshold) || edge_threshold < 1 || edge_threshold > 1e6) {
    return Fail(error, "edge_threshold must be in [1, 1e6]");
  }
  if (!std::isfinite(sigma) || sigma < 0.1 || sigma > 10) return Fail(error, "sigma must be in [0.1, 10]");
  if (num_threads < 0 || num_threads > kMaxThreads) {
    return Fail(error, "num_threads must be in [0, " + std::to_string(kMaxThreads) + "]");
  }
  if (tile_overlap_px < 0 || tile_overlap_px > 100000) return Fail(error, "tile_overlap_px must be in [0, 100000]");
  return true;
}

namespace {

// One pass: the pyramid is built once for detection and description.
// OpenCV's own cut (nfeatures) keeps every keypoint at least as strong as the
// max_features-th, ties included, so the sort and cut after it take the same
// set as sorting all of them would.
void DetectAndDescribe(const cv::Mat& grey, const SiftOptions& options, std::vector<cv::KeyPoint>* keypoints,
                       cv::Mat* descriptors) {
  auto sift = cv::SIFT::create(options.max_features, options.num_octave_layers, options.contrast_threshold,
                               options.edge_threshold, options.sigma);
  sift->detectAndCompute(grey, cv::noArray(), *keypoints, *descriptors);
}

// How many strips the image is cut into: one per thread, each owning at
// least kMinStripPx along the image's longer side.
constexpr int kMinStripPx = 64;
int SiftStrips(const cv::Mat& grey, const SiftOptions& options) {
  const int length = std::max(grey.cols, grey.rows);
  return std::max(1, std::min(ResolveThreads(options.num_threads), length / kMinStripPx));
}

// SIFT on strips cut across the image's longer side, each in its own thread:
// a strip reads tile_overlap_px beyond its own part on either side, and keeps
// the keypoints that lie in its own part. Each strip's cut at max_features
// keeps all of its own keypoints that the image's cut can keep.
void DetectAndDescribeInStrips(const cv::Mat& grey, const SiftOptions& options, int strips,
                               std::vector<cv::KeyPoint>* keypoints, cv::Mat* descriptors) {
  const bool along_x = grey.cols >= grey.rows;
  const int length = along_x ? grey.cols : grey.rows;
  std::vector<std::vector<cv::KeyPoint>> strip_keypoints(strips);
  std::vector<cv::Mat> strip_descriptors(strips);
  std::vector<std::exception_ptr> errors(strips);
  const auto run = [&](int s) {
    try {
      const int own_begin = static_cast<int>(static_cast<long long>(length) * s / strips);
      const int own_end = static_cast<int>(static_cast<long long>(length) * (s + 1) / strips);
      const int begin = std::max(0, own_begin - options.tile_overlap_px);
      const int end = std::min(length, own_end + options.tile_overlap_px);
      const cv::Rect rect = along_x ? cv::Rect(begin, 0, end - begin, grey.rows)
                                    : cv::Rect(0, begin, grey.cols, end - begin);
      std::vector<cv::KeyPoint> found;
      cv::Mat described;
      DetectAndDescribe(grey(rect), options, &found, &described);
      std::vector<cv::KeyPoint>& kept = strip_keypoints[s];
      std::vector<int> rows;
      for (size_t i = 0; i < found.size(); ++i) {
        cv::KeyPoint k = found[i];
        (along_x ? k.pt.x : k.pt.y) += static_cast<float>(begin);
        const float at = along_x ? k.pt.x : k.pt.y;
        if (at < static_cast<float>(own_begin) || at >= static_cast<float>(own_end)) continue;
        kept.push_back(k);
        rows.push_back(static_cast<int>(i));
      }
      strip_descriptors[s].create(static_cast<int>(rows.size()), Features::kDescriptorSize, CV_32F);
      for (size_t r = 0; r < rows.size(); ++r) described.row(rows[r]).copyTo(strip_descriptors[s].row(r));
    } catch (...) {
      errors[s] = std::current_exception();
    }
  };
  std::vector<std::thread> threads;
  for (int s = 1; s < strips; ++s) threads.emplace_back(run, s);
  run(0);
  for (auto& t : threads) t.join();
  for (const auto& e : errors) {
    if (e) std::rethrow_exception(e);
  }
  keypoints->clear();
  std::vector<cv::Mat> parts;
  for (int s = 0; s < strips; ++s) {
    keypoints->insert(keypoints->end(), strip_keypoints[s].begin(), strip_keypoints[s].end());
    if (!strip_descriptors[s].empty()) parts.push_back(strip_descriptors[s]);
  }
  if (parts.empty()) {
    descriptors->create(0, Features::kDescriptorSize, CV_32F);
  } else {
    cv::vconcat(parts, *descriptors);
  }
}

}  // namespace

Features ExtractFeatures(const ImageView<std::uint8_t>& image, const SiftOptions& options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("extract_features: " + error);
  const cv::Mat grey = GreyMat(image);
  // SIFT's octave count comes from log2(min side); below this there is
  // nothing to detect (and OpenCV fails), so the answer is no features.
  constexpr int kMinSidePx = 16;
  if (grey.rows < kMinSidePx || grey.cols < kMinSidePx) return Features();
  std::vector<cv::KeyPoint> detected;
  cv::Mat all_descriptors;
  const int strips = SiftStrips(grey, options);
  if (strips <= 1) {
    DetectAndDescribe(grey, options, &detected, &all_descriptors);
  } else {
    DetectAndDescribeInStrips(grey, options, strips, &detected, &all_descriptors);
  }
  // OpenCV detects in parallel and its order follows the threads: sort for a
  // deterministic result, strongest first, then keep the strongest.
  std::vector<int> order(detected.size());
  std::iota(order.begin(), order.end(), 0);
  const auto key = [&detected](int i) {
    const cv::KeyPoint& k = detected[i];
    return std::make_tuple(-k.response, k.pt.y, k.pt.x, k.size, k.angle, k.octave);
  };
  std::sort(order.begin(), order.end(), [&key](int a, int b) { return key(a) < key(b); });
  if (options.max_features > 0 && static_cast<int>(order.size()) > options.max_features) {
    order.resize(options.max_features);
  }
  std::vector<cv::KeyPoint> keypoints(order.size());
  cv::Mat descriptors(static_cast<int>(order.size()), Features::kDescriptorSize, CV_32F);
  for (size_t i = 0; i < order.size(); ++i) {
    keypoints[i] = detected[order[i]];
    all_descriptors.row(order[i]).copyTo(descriptors.row(static_cast<int>(i)));
  }
  Features f;
  const int n = static_cast<int>(keypoints.size());
  f.xy.resize(2 * n);
  f.scale.resize(n);
  f.orientation_rad.resize(n);
  f.response.resize(n);
  f.descriptors.resize(static_cast<size_t>(n) * Features::kDescriptorSize);
  for (int i = 0; i < n; ++i) {
    const cv::KeyPoint& k = keypoints[i];
    f.xy[2 * i] = k.pt.x;
    f.xy[2 * i + 1] = k.pt.y;
    f.scale[i] = 0.5f * k.size;
    f.orientation_rad[i] = static_cast<float>(k.angle * M_PI / 180.0);
    f.response[i] = k.response;
    float* d = &f.descriptors[static_cast<size_t>(i) * Features::kDescriptorSize];
    std::memcpy(d, descriptors.ptr<float>(i), Features::kDescriptorSize * sizeof(float));
    if (options.root_sift) {
      float l1 = 0.0f;
      for (int j = 0; j < Features::kDescriptorSize; ++j) l1 += std::abs(d[j]);
      const float inv = l1 > 0.0f ? 1.0f / l1 : 0.0f;
      for (int j = 0; j < Features::kDescriptorSize; ++j) d[j] = std::sqrt(std::abs(d[j]) * inv);
    }
  }
  return f;
}

bool MatchOptions::Check(std::string* error) const {
  if (!std::isfinite(ratio) || ratio <= 0.0 || ratio > 1.0) return Fail(error, "ratio must be in (0, 1]");
  if (num_trees < 1 || num_trees > 64) return Fail(error, "num_trees must be in [1, 64]");
  if (checks < 1) return Fail(error, "checks must be >= 1");
  if (num_threads < 0 || num_threads > kMaxThreads) {
    return Fail(error, "num_threads must be in [0, " + std::to_string(kMaxThreads) + "]");
  }
  return true;
}

namespace {

// `checked`: the features were checked already (a MatchIndex checks its own when made).
Matches MatchIndexed(const MatchIndex::Impl& index_a, const MatchIndex::Impl& index_b, const MatchOptions& options,
                     bool checked) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("match_features: " + error);
  const Features& a = *index_a.features;
  const Features& b = *index_b.features;
  if (!checked) {
    CheckMatchInput(a, "features_a");
    CheckMatchInput(b, "features_b");
  }
  Matches matches;
  if (b.size() < 2 || a.size() == 0) return matches;  // no ratio test without a second neighbour
  std::vector<int> first, second, back_first, back_second;
  std::vector<float> d1, d2, back_d1, back_d2;
  Knn2(index_b, a, options, &first, &second, &d1, &d2);
  const float ratio_sq = static_cast<float>(options.ratio * options.ratio);
  // The mutual check needs the nearest neighbour in a of only those features of
  // b that some feature of a chose: query just those (far fewer than b.size()).
  std::vector<int> back_of(b.size(), -1);
  if (options.cross_check) {
    std::vector<int> rows;
    std::vector<char> chosen(b.size(), 0);
    for (int i = 0; i < a.size(); ++i) {
      const int j = first[i];
      if (j >= 0 && d1[i] < ratio_sq * d2[i] && !chosen[j]) {
        chosen[j] = 1;
        rows.push_back(j);
      }
    }
    std::sort(rows.begin(), rows.end());
    Knn2(index_a, b, options, &back_first, &back_second, &back_d1, &back_d2, &rows);
    for (size_t r = 0; r < rows.size(); ++r) back_of[rows[r]] = back_first[r];
  }
  for (int i = 0; i < a.size(); ++i) {
    const int j = first[i];
    if (j < 0 || !(d1[i] < ratio_sq * d2[i])) continue;
    if (options.cross_check && back_of[j] != i) continue;
    matches.indices.emplace_back(i, j);
    matches.distances.push_back(std::sqrt(d1[i]));
  }
  return matches;
}

}  // namespace

MatchIndex::MatchIndex(Features features) {
  std::string error;
  if (!features.Check(&error)) throw std::invalid_argument("MatchIndex: " + error);
  impl_ = std::make_unique<Impl>(std::move(features));
}
MatchIndex::~MatchIndex() = default;
MatchIndex::MatchIndex(MatchIndex&&) noexcept = default;
MatchIndex& MatchIndex::operator=(MatchIndex&&) noexcept = default;

const Features& MatchIndex::features() const { return *impl_->features; }

int MatchIndex::num_forests() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return static_cast<int>(impl_->forests.size());
}

Matches MatchFeatures(const Features& a, const Features& b, const MatchOptions& options) {
  // Forests that live for this call only, over the caller's features.
  const MatchIndex::Impl index_a(&a), index_b(&b);
  return MatchIndexed(index_a, index_b, options, /*checked=*/false);
}

Matches MatchFeatures(const MatchIndex& a, const MatchIndex& b, const MatchOptions& options) {
  return MatchIndexed(a.impl(), b.impl(), options, /*checked=*/true);
}

}  // namespace gsvloc
