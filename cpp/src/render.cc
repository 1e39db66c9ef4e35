#include "gsvloc/render.h"
#include "gsvloc/threads.h"

#include <omp.h>

#if defined(__SSE2__)
#include <immintrin.h>
#endif

#include <algorithm>
#include <cmath>
#include <limits>
#include <mutex>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include <Eigen/Dense>

namespace gsvloc {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr int kLeafSize = 2;   // Nodes with this many quads or fewer are leaves.
constexpr int kMaxDepth = 60;  // Deeper nodes are leaves: bounds the ray stack.
// Isotropic texture filtering: cap how much a grazing angle enlarges the
// footprint, so that distant ground blurs but does not wash out.
constexpr double kMaxAnisotropy = 4.0;

struct MipLevel {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> bgr;  // Packed HxWx3.
};

struct Texture {
  std::vector<MipLevel> levels;
};

struct QuadData {
  Eigen::Vector3d origin, edge_u, edge_v, normal;
  double inv_len2_u, inv_len2_v;
  double repeat_u, repeat_v;
  double texel_m;  // Size of a level-0 texel on the surface, metres.
  float shade;
  int texture;
};

// A tree node. Boxes are float, padded outwards, in 4 lanes (the 4th spans
// everything) so that the slab test runs in SSE registers.
struct alignas(16) Node {
  float lo[4];
  float hi[4];
  int first;  // Leaf: first index into order; inner: right child.
  int count;  // Leaf: number of quads; inner: 0.
};

// A ray prepared for box tests: origin and inverse direction in 4 float lanes.
struct alignas(16) BoxRay {
  float origin[4];
  float inv_dir[4];
};

MipLevel Downsample(const MipLevel& src) {
  MipLevel dst;
  dst.width = std::max(1, src.width / 2);
  dst.height = std::max(1, src.height / 2);
  dst.bgr.resize(static_cast<size_t>(dst.width) * dst.height * 3);
  for (int y = 0; y < dst.height; ++y) {
    const int y0 = std::min(2 * y, src.height - 1);
    const int y1 = std::min(2 * y + 1, src.height - 1);
    for (int x = 0; x < dst.width; ++x) {
      const int x0 = std::min(2 * x, src.width - 1);
      const int x1 = std::min(2 * x + 1, src.width - 1);
      for (int c = 0; c < 3; ++c) {
        const auto at = [&](int yy, int xx) {
          return static_cast<int>(
              src.bgr[(static_cast<size_t>(yy) * src.width + xx) * 3 + c]);
        };
        dst.bgr[(static_cast<size_t>(y) * dst.width + x) * 3 + c] =
            static_cast<std::uint8_t>(
                (at(y0, x0) + at(y0, x1) + at(y1, x0) + at(y1, x1) + 2) / 4);
      }
    }
  }
  return dst;
}

// Bilinear sample with wrap-around of level `level` at texture coordinates
// (s, t) in repeats (any real numbers), into rgb[3].
void SampleLevel(const MipLevel& level, double s, double t, float* rgb) {
  const double fx = (s - std::floor(s)) * level.width - 0.5;
  const double fy = (t - std::floor(t)) * level.height - 0.5;
  const double x0f = std::floor(fx);
  const double y0f = std::floor(fy);
  const float ax = static_cast<float>(fx - x0f);
  const float ay = static_cast<float>(fy - y0f);
  const int w = level.width;
  const int h = level.height;
  // fx, fy are in [-0.5, size - 0.5): only -1 needs wrapping.
  int x0 = static_cast<int>(x0f);
  int y0 = static_cast<int>(y0f);
  x0 = x0 < 0 ? w - 1 : std::min(x0, w - 1);
  y0 = y0 < 0 ? h - 1 : std::min(y0, h - 1);
  const int x1 = x0 + 1 == w ? 0 : x0 + 1;
  const int y1 = y0 + 1 == h ? 0 : y0 + 1;
  const std::uint8_t* r0 = level.bgr.data() + static_cast<size_t>(y0) * w * 3;
  const std::uint8_t* r1 = level.bgr.data() + static_cast<size_t>(y1) * w * 3;
  for (int c = 0; c < 3; ++c) {
    const float top = r0[x0 * 3 + c] + ax * (r0[x1 * 3 + c] - r0[x0 * 3 + c]);
    const float bottom =
        r1[x0 * 3 + c] + ax * (r1[x1 * 3 + c] - r1[x0 * 3 + c]);
    rgb[c] = top + ay * (bottom - top);
  }
}

BoxRay MakeBoxRay(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir) {
  BoxRay ray;
  for (int a = 0; a < 3; ++a) {
    // A zero component would make 0 * inf = NaN in the slab test.
    const double d = std::abs(dir[a]) < 1e-12 ? std::copysign(1e-12, dir[a]) : dir[a];
    ray.origin[a] = static_cast<float>(origin[a]);
    ray.inv_dir[a] = static_cast<float>(1.0 / d);
  }
  ray.origin[3] = 0.0f;
  ray.inv_dir[3] = 1.0f;
  return ray;
}

// Ray-box slab test; returns the entry distance or infinity.
inline double BoxEntry(const Node& node, const BoxRay& ray, double t_max) {
#if defined(__SSE2__)
  const __m128 o = _mm_load_ps(ray.origin);
  const __m128 inv = _mm_load_ps(ray.inv_dir);
  const __m128 t_lo = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(node.lo), o), inv);
  const __m128 t_hi = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(node.hi), o), inv);
  __m128 near = _mm_min_ps(t_lo, t_hi);
  __m128 far = _mm_max_ps(t_lo, t_hi);
  near = _mm_max_ps(near, _mm_shuffle_ps(near, near, _MM_SHUFFLE(2, 3, 0, 1)));
  near = _mm_max_ps(near, _mm_shuffle_ps(near, near, _MM_SHUFFLE(1, 0, 3, 2)));
  far = _mm_min_ps(far, _mm_shuffle_ps(far, far, _MM_SHUFFLE(2, 3, 0, 1)));
  far = _mm_min_ps(far, _mm_shuffle_ps(far, far, _MM_SHUFFLE(1, 0, 3, 2)));
  const double t0 = std::max(0.0, static_cast<double>(_mm_cvtss_f32(near)));
  const double t1 = std::min(t_max, static_cast<double>(_mm_cvtss_f32(far)));
#else
  double t0 = 0.0, t1 = t_max;
  for (int a = 0; a < 3; ++a) {
    double near = (node.lo[a] - ray.origin[a]) * static_cast<double>(ray.inv_dir[a]);
    double far = (node.hi[a] - ray.origin[a]) * static_cast<double>(ray.inv_dir[a]);
    if (near > far) std::swap(near, far);
    t0 = std::max(t0, near);
    t1 = std::min(t1, far);
  }
#endif
  return t0 > t1 ? kInf : t0;
}

}  // namespace

struct Scene::Impl {
  std::vector<Texture> textures;
  std::vector<QuadData> quads;
  Eigen::Vector3d sky_zenith{235.0, 200.0, 150.0};  // BGR, light blue
  Eigen::Vector3d sky_horizon{245.0, 235.0, 225.0};

  mutable std::mutex build_mutex;
  mutable bool built = false;
  mutable std::vector<Node> nodes;
  mutable std::vector<int> order;  // Quad indices, grouped by leaf.
  mutable std::vector<int> large;  // Quads too big for the tree, e.g. ground.

  void BuildIfNeeded() const {
    std::lock_guard<std::mutex> lock(build_mutex);
    if (built) return;
    nodes.clear();
    order.clear();
    large.clear();
    // A quad spanning a large part of the scene (the ground) would make every
    // box it is in as large as the scene; such quads are tested on every ray
    // instead, which also gives the tree an early bound to cull against.
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(kInf);
    Eigen::Vector3d hi = -lo;
    for (int i = 0; i < static_cast<int>(quads.size()); ++i) Bounds(i, &lo, &hi);
    const double scene_extent = (hi - lo).maxCoeff();
    for (int i = 0; i < static_cast<int>(quads.size()); ++i) {
      Eigen::Vector3d qlo = Eigen::Vector3d::Constant(kInf), qhi = -qlo;
      Bounds(i, &qlo, &qhi);
      ((qhi - qlo).maxCoeff() > 0.25 * scene_extent ? large : order).push_back(i);
    }
    if (!order.empty()) Build(0, static_cast<int>(order.size()));
    built = true;
  }

  void Bounds(int i, Eigen::Vector3d* lo, Eigen::Vector3d* hi) const {
    const QuadData& q = quads[i];
    const Eigen::Vector3d corners[4] = {q.origin, q.origin + q.edge_u,
                                        q.origin + q.edge_v,
                                        q.origin + q.edge_u + q.edge_v};
    for (const auto& c : corners) {
      *lo = lo->cwiseMin(c);
      *hi = hi->cwiseMax(c);
    }
  }

  static double HalfArea(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
    const Eigen::Vector3d d = (hi - lo).cwiseMax(0.0);
    return d.x() * d.y() + d.y() * d.z() + d.z() * d.x();
  }

  // Builds the subtree over order[begin, end) with a binned surface-area
  // heuristic and returns its node index.
  int Build(int begin, int end, int depth = 0) const {
    constexpr int kBins = 16;
    const int index = static_cast<int>(nodes.size());
    nodes.push_back(Node{});
    const Eigen::Vector3d empty_lo = Eigen::Vector3d::Constant(kInf);
    const Eigen::Vector3d empty_hi = Eigen::Vector3d::Constant(-kInf);
    Eigen::Vector3d lo = empty_lo, hi = empty_hi;    // of the quads
    Eigen::Vector3d clo = empty_lo, chi = empty_hi;  // of their centres
    std::vector<Eigen::Vector3d> blo(end - begin, empty_lo), bhi(end - begin, empty_hi);
    for (int k = begin; k < end; ++k) {
      Bounds(order[k], &blo[k - begin], &bhi[k - begin]);
      lo = lo.cwiseMin(blo[k - begin]);
      hi = hi.cwiseMax(bhi[k - begin]);
      const Eigen::Vector3d centre = 0.5 * (blo[k - begin] + bhi[k - begin]);
      clo = clo.cwiseMin(centre);
      chi = chi.cwiseMax(centre);
    }
    // Pad outwards by more than float rounding, and give flat boxes a volume.
    for (int a = 0; a < 3; ++a) {
      const double pad = 1e-4 + 1e-6 * std::max(std::abs(lo[a]), std::abs(hi[a]));
      nodes[index].lo[a] = static_cast<float>(lo[a] - pad);
      nodes[index].hi[a] = static_cast<float>(hi[a] + pad);
    }
    nodes[index].lo[3] = -std::numeric_limits<float>::infinity();
    nodes[index].hi[3] = std::numeric_limits<float>::infinity();
    const int n = end - begin;
    int best_axis = -1, best_split = 0;
    double best_cost = n;  // cost of a leaf, in quad tests per unit area
    for (int axis = 0; axis < 3 && n > kLeafSize && depth < kMaxDepth; ++axis) {
      const double extent = chi[axis] - clo[axis];
      if (extent <= 0.0) continue;
      int count[kBins] = {};
      Eigen::Vector3d bin_lo[kBins], bin_hi[kBins];
      for (int b = 0; b < kBins; ++b) bin_lo[b] = empty_lo, bin_hi[b] = empty_hi;
      for (int k = 0; k < n; ++k) {
        const double c = 0.5 * (blo[k][axis] + bhi[k][axis]);
        const int b = std::min(kBins - 1, static_cast<int>((c - clo[axis]) / extent * kBins));
        ++count[b];
        bin_lo[b] = bin_lo[b].cwiseMin(blo[k]);
        bin_hi[b] = bin_hi[b].cwiseMax(bhi[k]);
      }
      const double parent = std::max(HalfArea(lo, hi), 1e-12);
      for (int split = 1; split < kBins; ++split) {
        Eigen::Vector3d llo = empty_lo, lhi = empty_hi, rlo = empty_lo, rhi = empty_hi;
        int nl = 0, nr = 0;
        for (int b = 0; b < split; ++b) {
          nl += count[b];
          llo = llo.cwiseMin(bin_lo[b]);
          lhi = lhi.cwiseMax(bin_hi[b]);
        }
        for (int b = split; b < kBins; ++b) {
          nr += count[b];
          rlo = rlo.cwiseMin(bin_lo[b]);
          rhi = rhi.cwiseMax(bin_hi[b]);
        }
        if (nl == 0 || nr == 0) continue;
        const double cost = 0.5 + (nl * HalfArea(llo, lhi) + nr * HalfArea(rlo, rhi)) / parent;
        if (cost < best_cost) {
          best_cost = cost;
          best_axis = axis;
          best_split = split;
        }
      }
    }
    if (best_axis < 0) {
      nodes[index].first = begin;
      nodes[index].count = n;
      return index;
    }
    const double extent = chi[best_axis] - clo[best_axis];
    const auto in_left = [&](int quad) {
      Eigen::Vector3d qlo = empty_lo, qhi = empty_hi;
      Bounds(quad, &qlo, &qhi);
      const double c = 0.5 * (qlo[best_axis] + qhi[best_axis]);
      return std::min(kBins - 1, static_cast<int>((c - clo[best_axis]) / extent * kBins)) < best_split;
    };
    const int mid = static_cast<int>(
        std::partition(order.begin() + begin, order.begin() + end, in_left) - order.begin());
    Build(begin, mid, depth + 1);
    const int right = Build(mid, end, depth + 1);
    nodes[index].first = right;
    nodes[index].count = 0;
    return index;
  }

  // Tests one quad against the ray; updates best, a and b on a closer hit.
  inline void TestQuad(int qi, const Eigen::Vector3d& origin,
                       const Eigen::Vector3d& dir, RayHit* best, double* a_out,
                       double* b_out) const {
    const QuadData& q = quads[qi];
    const double denom = q.normal.dot(dir);
    if (std::abs(denom) < 1e-12) return;
    const double t = q.normal.dot(q.origin - origin) / denom;
    if (!(t > 1e-9 && t < best->distance_m)) return;  // also rejects NaN
    const Eigen::Vector3d rel = origin + t * dir - q.origin;
    const double a = rel.dot(q.edge_u) * q.inv_len2_u;
    if (a < 0.0 || a > 1.0) return;
    const double b = rel.dot(q.edge_v) * q.inv_len2_v;
    if (b < 0.0 || b > 1.0) return;
    *best = {t, qi};
    *a_out = a;
    *b_out = b;
  }

  // Closest hit along origin + t * dir (dir unit length).
  // `hint` is a quad likely to be hit (the previous pixel's): testing it first
  // gives a tight bound that culls most of the tree.
  RayHit Trace(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir,
               double* a_out, double* b_out, int hint = -1) const {
    RayHit best{kInf, -1};
    if (hint >= 0) TestQuad(hint, origin, dir, &best, a_out, b_out);
    for (const int qi : large) TestQuad(qi, origin, dir, &best, a_out, b_out);
    if (nodes.empty()) return best;
    const BoxRay box_ray = MakeBoxRay(origin, dir);
    struct Entry {
      int node;
      double t;
    };
    // Each level leaves at most one entry behind; Build() caps the depth.
    Entry stack[kMaxDepth + 2];
    int top = 0;
    const double t_root = BoxEntry(nodes[0], box_ray, best.distance_m);
    if (t_root != kInf) stack[top++] = {0, t_root};
    while (top > 0) {
      const Entry entry = stack[--top];
      if (entry.t >= best.distance_m) continue;  // a closer hit came since
      const Node& node = nodes[entry.node];
      if (node.count > 0) {
        for (int k = node.first; k < node.first + node.count; ++k) {
          TestQuad(order[k], origin, dir, &best, a_out, b_out);
        }
        continue;
      }
      // Push the farther child first so that the nearer one is visited next.
      const int left = entry.node + 1;
      const int right = node.first;
      const double tl = BoxEntry(nodes[left], box_ray, best.distance_m);
      const double tr = BoxEntry(nodes[right], box_ray, best.distance_m);
      if (tl <= tr) {
        if (tr != kInf) stack[top++] = {right, tr};
        if (tl != kInf) stack[top++] = {left, tl};
      } else {
        if (tl != kInf) stack[top++] = {left, tl};
        if (tr != kInf) stack[top++] = {right, tr};
      }
    }
    return best;
  }

  // Colour seen along a unit ray; pixel_angle is the angle one pixel spans.
  // Returns the quad hit (-1 for the sky), to serve as the next pixel's hint.
  int Shade(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir,
            double pixel_angle, int hint, std::uint8_t* out, float* depth) const {
    double a = 0.0, b = 0.0;
    const RayHit hit = Trace(origin, dir, &a, &b, hint);
    if (depth != nullptr) *depth = static_cast<float>(hit.distance_m);
    if (hit.quad < 0) {
      const double up = std::sqrt(std::max(0.0, dir.z()));
      for (int c = 0; c < 3; ++c) {
        out[c] = static_cast<std::uint8_t>(std::lround(
            sky_horizon[c] + up * (sky_zenith[c] - sky_horizon[c])));
      }
      return -1;
    }
    const QuadData& q = quads[hit.quad];
    const Texture& tex = textures[q.texture];
    const double cos_incidence = std::abs(q.normal.dot(dir));
    const double stretch = std::min(1.0 / std::max(cos_incidence, 1e-9),
                                    kMaxAnisotropy);
    const double footprint = hit.distance_m * pixel_angle * stretch;
    const double lod = std::max(0.0, std::log2(footprint / q.texel_m));
    const int max_level = static_cast<int>(tex.levels.size()) - 1;
    const int l0 = std::min(static_cast<int>(lod), max_level);
    const int l1 = std::min(l0 + 1, max_level);
    const float blend = static_cast<float>(std::min(lod - l0, 1.0));
    const double s = a * q.repeat_u;
    const double t = (1.0 - b) * q.repeat_v;
    float c0[3], c1[3];
    SampleLevel(tex.levels[l0], s, t, c0);
    SampleLevel(tex.levels[l1], s, t, c1);
    for (int c = 0; c < 3; ++c) {
      const float value = (c0[c] + blend * (c1[c] - c0[c])) * q.shade;
      out[c] = static_cast<std::uint8_t>(std::clamp(value + 0.5f, 0.0f, 255.0f));
    }
    return hit.quad;
  }
};

bool RenderOptions::Check(std::string* error) const {
  if (num_threads < 0 || num_threads > kMaxThreads) {
    if (error != nullptr) *error = "num_threads must be in [0, " + std::to_string(kMaxThreads) + "]";
    return false;
  }
  return true;
}

Scene::Scene() : impl_(std::make_unique<Impl>()) {}
Scene::~Scene() = default;
Scene::Scene(Scene&&) noexcept = default;
Scene& Scene::operator=(Scene&&) noexcept = default;

int Scene::AddTexture(const ImageView<std::uint8_t>& image) {
  if (image.data == nullptr || image.width <= 0 || image.height <= 0 ||
      image.channels != 3) {
    std::ostringstream msg;
    msg << "Scene.add_texture: image must be a non-empty HxWx3 uint8 image (got "
        << image.height << "x" << image.width << "x" << image.channels << ")";
    throw std::invalid_argument(msg.str());
  }
  Texture tex;
  MipLevel base;
  base.width = image.width;
  base.height = image.height;
  base.bgr.resize(static_cast<size_t>(image.width) * image.height * 3);
  for (int y = 0; y < image.height; ++y) {
    for (int x = 0; x < image.width; ++x) {
      for (int c = 0; c < 3; ++c) {
        base.bgr[(static_cast<size_t>(y) * image.width + x) * 3 + c] =
            image.data[y * image.row_stride + x * image.col_stride +
                       c * image.channel_stride];
      }
    }
  }
  tex.levels.push_back(std::move(base));
  while (tex.levels.back().width > 1 || tex.levels.back().height > 1) {
    tex.levels.push_back(Downsample(tex.levels.back()));
  }
  impl_->textures.push_back(std::move(tex));
  return static_cast<int>(impl_->textures.size()) - 1;
}

int Scene::AddQuad(const Quad& quad) {
  const auto fail = [](const std::string& why) {
    throw std::invalid_argument("Scene.add_quad: " + why);
  };
  if (!quad.origin.allFinite() || !quad.edge_u.allFinite() ||
      !quad.edge_v.allFinite() || !std::isfinite(quad.repeat_u) ||
      !std::isfinite(quad.repeat_v) || !std::isfinite(quad.shade)) {
    fail("origin, edges, repeats and shade must be finite");
  }
  // A local scene: coordinates within 10,000 km keep every product finite.
  constexpr double kMaxCoordinate = 1e7;
  if (quad.origin.cwiseAbs().maxCoeff() > kMaxCoordinate || quad.edge_u.norm() > kMaxCoordinate ||
      quad.edge_v.norm() > kMaxCoordinate || quad.repeat_u > 1e6 || quad.repeat_v > 1e6) {
    fail("origin and edges must be within 1e7 m and repeats at most 1e6");
  }
  const double lu = quad.edge_u.norm();
  const double lv = quad.edge_v.norm();
  if (lu < 1e-9 || lv < 1e-9) fail("edge_u and edge_v must be non-zero");
  if (std::abs(quad.edge_u.dot(quad.edge_v)) > 1e-6 * lu * lv) {
    fail("edge_u and edge_v must be orthogonal");
  }
  if (quad.repeat_u <= 0.0 || quad.repeat_v <= 0.0) {
    fail("repeat_u and repeat_v must be positive");
  }
  if (quad.shade < 0.0 || quad.shade > 4.0) fail("shade must be in [0, 4]");
  if (quad.texture < 0 ||
      quad.texture >= static_cast<int>(impl_->textures.size())) {
    std::ostringstream msg;
    msg << "texture " << quad.texture << " does not exist (the scene has "
        << impl_->textures.size() << ")";
    fail(msg.str());
  }
  QuadData q;
  q.origin = quad.origin;
  q.edge_u = quad.edge_u;
  q.edge_v = quad.edge_v;
  q.normal = quad.edge_u.cross(quad.edge_v).normalized();
  q.inv_len2_u = 1.0 / (lu * lu);
  q.inv_len2_v = 1.0 / (lv * lv);
  q.repeat_u = quad.repeat_u;
  q.repeat_v = quad.repeat_v;
  q.shade = static_cast<float>(quad.shade);
  q.texture = quad.texture;
  const MipLevel& base = impl_->textures[quad.texture].levels[0];
  q.texel_m = std::min(lu / (quad.repeat_u * base.width),
                       lv / (quad.repeat_v * base.height));
  std::lock_guard<std::mutex> lock(impl_->build_mutex);
  impl_->quads.push_back(q);
  impl_->built = false;
  return static_cast<int>(impl_->quads.size()) - 1;
}

void Scene::SetSky(const Eigen::Vector3d& zenith, const Eigen::Vector3d& horizon) {
  if (!zenith.allFinite() || !horizon.allFinite() || zenith.minCoeff() < 0 ||
      horizon.minCoeff() < 0 || zenith.maxCoeff() > 255 ||
      horizon.maxCoeff() > 255) {
    throw std::invalid_argument(
        "Scene.set_sky: colours must be finite and in [0, 255]");
  }
  impl_->sky_zenith = zenith;
  impl_->sky_horizon = horizon;
}

int Scene::num_quads() const { return static_cast<int>(impl_->quads.size()); }
int Scene::num_textures() const {
  return static_cast<int>(impl_->textures.size());
}

RayHit Scene::Intersect(const Eigen::Vector3d& origin,
                        const Eigen::Vector3d& direction) const {
  if (!origin.allFinite() || !direction.allFinite() ||
      direction.squaredNorm() == 0.0) {
    throw std::invalid_argument(
        "Scene.intersect: origin and direction must be finite, direction "
        "non-zero");
  }
  impl_->BuildIfNeeded();
  double a, b;
  return impl_->Trace(origin, direction.normalized(), &a, &b);
}

namespace {

void CheckRender(const RenderOptions& options, const Eigen::Vector3d& center,
                 const std::uint8_t* out, const char* fn) {
  std::string error;
  if (!options.Check(&error)) {
    throw std::invalid_argument(std::string(fn) + ": " + error);
  }
  if (!center.allFinite()) {
    throw std::invalid_argument(std::string(fn) + ": center_enu must be finite");
  }
  if (out == nullptr) {
    throw std::invalid_argument(std::string(fn) + ": out must not be null");
  }
}

int Threads(const RenderOptions& options) { return ResolveThreads(options.num_threads); }

}  // namespace

void Scene::RenderPinhole(const Camera& camera,
                          const Eigen::Matrix3d& enu_from_cam,
                          const Eigen::Vector3d& center_enu,
                          const RenderOptions& options, std::uint8_t* out,
                          float* depth_m) const {
  CheckRender(options, center_enu, out, "Scene.render_pinhole");
  std::string error;
  if (!camera.Check(&error)) {
    throw std::invalid_argument("Scene.render_pinhole: invalid camera: " +
                                error);
  }
  if (!enu_from_cam.allFinite() ||
      !(enu_from_cam.transpose() * enu_from_cam).isIdentity(1e-6) ||
      enu_from_cam.determinant() < 0.0) {
    throw std::invalid_argument(
        "Scene.render_pinhole: enu_from_cam must be a rotation matrix");
  }
  impl_->BuildIfNeeded();
  const double pixel_angle = 1.0 / std::min(camera.fx, camera.fy);
#pragma omp parallel for schedule(dynamic, 4) num_threads(Threads(options))
  for (int y = 0; y < camera.height; ++y) {
    int hint = -1;
    for (int x = 0; x < camera.width; ++x) {
      const Eigen::Vector3d ray((x - camera.cx) / camera.fx,
                                (y - camera.cy) / camera.fy, 1.0);
      const Eigen::Vector3d dir = (enu_from_cam * ray).normalized();
      const size_t i = static_cast<size_t>(y) * camera.width + x;
      hint = impl_->Shade(center_enu, dir, pixel_angle, hint, out + 3 * i,
                          depth_m == nullptr ? nullptr : depth_m + i);
    }
  }
}

void Scene::RenderPanorama(int width, int height,
                           const Eigen::Vector3d& center_enu,
                           double heading_deg, double pitch_deg,
                           double roll_deg, const RenderOptions& options,
                           std::uint8_t* out, float* depth_m) const {
  CheckRender(options, center_enu, out, "Scene.render_panorama");
  if (width <= 0 || height <= 0) {
    std::ostringstream msg;
    msg << "Scene.render_panorama: width and height must be positive (got "
        << width << "x" << height << ")";
    throw std::invalid_argument(msg.str());
  }
  if (!std::isfinite(heading_deg) || !std::isfinite(pitch_deg) ||
      !std::isfinite(roll_deg)) {
    throw std::invalid_argument(
        "Scene.render_panorama: heading_deg, pitch_deg and roll_deg must be "
        "finite");
  }
  impl_->BuildIfNeeded();
  const Eigen::Matrix3d enu_from_pano =
      EnuFromPano(heading_deg, pitch_deg, roll_deg);
  const double pixel_angle = 2.0 * M_PI / width;
  // The direction of pixel (u, v) in the panorama's own frame is
  // (cos e sin a, cos e cos a, sin e): tabulate a per column, e per row.
  std::vector<double> sin_az(width), cos_az(width);
  for (int u = 0; u < width; ++u) {
    const Eigen::Vector3d d =
        EnuDirectionFromPanoPixel(Eigen::Vector2d(u, height / 2), width, height, 0.0);
    const double horiz = std::hypot(d.x(), d.y());
    sin_az[u] = d.x() / horiz;
    cos_az[u] = d.y() / horiz;
  }
#pragma omp parallel for schedule(dynamic, 4) num_threads(Threads(options))
  for (int v = 0; v < height; ++v) {
    const double elevation = M_PI / 2 - (v + 0.5) / height * M_PI;
    const double cos_el = std::cos(elevation), sin_el = std::sin(elevation);
    int hint = -1;
    for (int u = 0; u < width; ++u) {
      const Eigen::Vector3d dir =
          enu_from_pano *
          Eigen::Vector3d(cos_el * sin_az[u], cos_el * cos_az[u], sin_el);
      const size_t i = static_cast<size_t>(v) * width + u;
      hint = impl_->Shade(center_enu, dir, pixel_angle, hint, out + 3 * i,
                          depth_m == nullptr ? nullptr : depth_m + i);
    }
  }
}

}  // namespace gsvloc
