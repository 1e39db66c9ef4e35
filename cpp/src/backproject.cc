#include "gsvloc/backproject.h"

#include <omp.h>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstring>
#include <sstream>
#include <stdexcept>
#include <type_traits>
#include <vector>

#include <Eigen/Geometry>

namespace gsvloc {
namespace {

constexpr double kDegToRad = M_PI / 180.0;
constexpr double kRadToDeg = 180.0 / M_PI;

// atan(t) for t in [0, 1] as t * P(t^2): a degree-7 polynomial in t^2 fitted
// for minimal maximum error. In float arithmetic the error is below 1.5e-7 rad
// (1.6e-4 px on an 6656 px wide panorama); the unit tests hold it to that.
inline float AtanUnit(float t) {
  const float s = t * t;
  float p = -0.004054558929055929f;
  p = p * s + 0.021862929686903954f;
  p = p * s - 0.05591228976845741f;
  p = p * s + 0.09642194956541061f;
  p = p * s - 0.1390862911939621f;
  p = p * s + 0.19946566224098206f;
  p = p * s - 0.33329859375953674f;
  p = p * s + 0.9999993443489075f;
  return p * t;
}

// Branch-free atan2 in float, so that the row loop vectorises.
inline float FastAtan2(float y, float x) {
  const float ax = std::fabs(x);
  const float ay = std::fabs(y);
  const float hi = ax > ay ? ax : ay;
  const float lo = ax > ay ? ay : ax;
  const float t = lo / (hi > 1e-30f ? hi : 1e-30f);
  float r = AtanUnit(t);
  r = ay > ax ? static_cast<float>(M_PI_2) - r : r;
  r = x < 0.0f ? static_cast<float>(M_PI) - r : r;
  return y < 0.0f ? -r : r;
}

// Continuous panorama coordinates of one output row. The ENU direction of
// pixel x is base + x * step. u comes out wrapped into [0, W) and v in
// [-0.5, H - 0.5], so that the gather can floor by truncation.
__attribute__((target_clones("arch=x86-64-v3", "default"))) void RowCoords(
    const float* __restrict base, const float* __restrict step, int width,
    float u_scale, float u_offset, float v_scale, float v_offset,
    float pano_width, float* __restrict u, float* __restrict v) {
  const float b0 = base[0], b1 = base[1], b2 = base[2];
  const float s0 = step[0], s1 = step[1], s2 = step[2];
#pragma omp simd
  for (int x = 0; x < width; ++x) {
    const float xf = static_cast<float>(x);
    const float east = b0 + xf * s0;
    const float north = b1 + xf * s1;
    const float up = b2 + xf * s2;
    const float horiz = std::sqrt(east * east + north * north);
    // u_offset is in [0, W) and the azimuth term in [-W/2, W/2].
    float uf = FastAtan2(east, north) * u_scale + u_offset;
    uf = uf < 0.0f ? uf + pano_width : uf;
    uf = uf >= pano_width ? uf - pano_width : uf;
    u[x] = uf;
    v[x] = v_offset - FastAtan2(up, horiz) * v_scale;
  }
}

// The four taps of a bilinear sample at (u, v) from RowCoords: u in [0, W)
// wraps horizontally, v in [-0.5, H - 0.5] clamps to the edge rows.
struct Taps {
  std::ptrdiff_t row0, row1;  // Row offsets, elements.
  int col0, col1;             // Columns in [0, W).
  float ax, ay;               // Weights of col1 and row1.
};

template <typename T>
inline Taps TapsAt(const ImageView<T>& pano, float uf, float vf) {
  Taps taps;
  // Both are non-negative here, so truncation floors.
  const int x0 = std::min(static_cast<int>(uf), pano.width - 1);
  const float v1 = vf + 1.0f;
  const int y1 = static_cast<int>(v1);
  taps.ax = uf - static_cast<float>(x0);
  taps.ay = v1 - static_cast<float>(y1);
  taps.col0 = x0;
  taps.col1 = x0 + 1 == pano.width ? 0 : x0 + 1;
  taps.row0 = std::clamp(y1 - 1, 0, pano.height - 1) * pano.row_stride;
  taps.row1 = std::min(y1, pano.height - 1) * pano.row_stride;
  return taps;
}

// Bilinear gather of one output row. kPacked means col_stride == C and
// channel_stride == 1, which lets the compiler fold the address arithmetic.
template <typename T, int C, bool kPacked>
void GatherRow(const ImageView<T>& pano, const float* u, const float* v,
               int width, T* out) {
  const std::ptrdiff_t cs = kPacked ? C : pano.col_stride;
  const std::ptrdiff_t chs = kPacked ? 1 : pano.channel_stride;
  for (int x = 0; x < width; ++x) {
    const Taps t = TapsAt(pano, u[x], v[x]);
    const T* p00 = pano.data + t.row0 + t.col0 * cs;
    const T* p01 = pano.data + t.row0 + t.col1 * cs;
    const T* p10 = pano.data + t.row1 + t.col0 * cs;
    const T* p11 = pano.data + t.row1 + t.col1 * cs;
    T* o = out + static_cast<std::ptrdiff_t>(x) * C;
    for (int c = 0; c < C; ++c) {
      const float a = static_cast<float>(p00[c * chs]);
      const float b = static_cast<float>(p01[c * chs]);
      const float d = static_cast<float>(p10[c * chs]);
      const float e = static_cast<float>(p11[c * chs]);
      const float top = a + t.ax * (b - a);
      const float bottom = d + t.ax * (e - d);
      const float value = top + t.ay * (bottom - top);
      if constexpr (std::is_same_v<T, std::uint8_t>) {
        o[c] = static_cast<std::uint8_t>(value + 0.5f);
      } else {
        o[c] = value;
      }
    }
  }
}

#if defined(__SSE2__)
// One 3- or 4-channel uint8 pixel as four float lanes. Reads exactly C bytes,
// so the last pixel of a buffer is safe.
template <int C>
inline __m128 LoadPixelU8(const std::uint8_t* p) {
  std::uint32_t bits;
  if constexpr (C == 4) {
    std::memcpy(&bits, p, 4);
  } else {
    // Assemble in a register: a 3-byte memcpy into a 4-byte slot would stall
    // on store forwarding.
    std::uint16_t low;
    std::memcpy(&low, p, 2);
    bits = low | (static_cast<std::uint32_t>(p[2]) << 16);
  }
  const __m128i zero = _mm_setzero_si128();
  __m128i lanes = _mm_cvtsi32_si128(static_cast<int>(bits));
  lanes = _mm_unpacklo_epi8(lanes, zero);
  lanes = _mm_unpacklo_epi16(lanes, zero);
  return _mm_cvtepi32_ps(lanes);
}

// The packed 3- and 4-channel uint8 case, all channels of a pixel at once.
// Same arithmetic as GatherRow, so both give identical bytes.
template <int C>
void GatherRowU8Simd(const ImageView<std::uint8_t>& pano, const float* u,
                     const float* v, int width, std::uint8_t* out) {
  const __m128 half = _mm_set1_ps(0.5f);
  for (int x = 0; x < width; ++x) {
    const Taps t = TapsAt(pano, u[x], v[x]);
    const std::uint8_t* r0 = pano.data + t.row0;
    const std::uint8_t* r1 = pano.data + t.row1;
    const __m128 a = LoadPixelU8<C>(r0 + t.col0 * C);
    const __m128 b = LoadPixelU8<C>(r0 + t.col1 * C);
    const __m128 d = LoadPixelU8<C>(r1 + t.col0 * C);
    const __m128 e = LoadPixelU8<C>(r1 + t.col1 * C);
    const __m128 ax = _mm_set1_ps(t.ax);
    const __m128 ay = _mm_set1_ps(t.ay);
    const __m128 top = _mm_add_ps(a, _mm_mul_ps(ax, _mm_sub_ps(b, a)));
    const __m128 bottom = _mm_add_ps(d, _mm_mul_ps(ax, _mm_sub_ps(e, d)));
    const __m128 value =
        _mm_add_ps(top, _mm_mul_ps(ay, _mm_sub_ps(bottom, top)));
    __m128i bytes = _mm_cvttps_epi32(_mm_add_ps(value, half));
    bytes = _mm_packs_epi32(bytes, bytes);
    bytes = _mm_packus_epi16(bytes, bytes);
    const std::uint32_t bits =
        static_cast<std::uint32_t>(_mm_cvtsi128_si32(bytes));
    std::memcpy(out + static_cast<std::ptrdiff_t>(x) * C, &bits, C);
  }
}
#endif  // __SSE2__

template <typename T>
using GatherFn = void (*)(const ImageView<T>&, const float*, const float*, int,
                          T*);

template <typename T, int C>
GatherFn<T> PickGather(const ImageView<T>& pano) {
  const bool packed = pano.col_stride == C && pano.channel_stride == 1;
#if defined(__SSE2__)
  if constexpr (std::is_same_v<T, std::uint8_t> && C >= 3) {
    if (packed) return &GatherRowU8Simd<C>;
  }
#endif
  return packed ? &GatherRow<T, C, true> : &GatherRow<T, C, false>;
}

template <typename T>
void CheckInputs(const ImageView<T>& pano, const Camera& camera,
                 const BackprojectOptions& options, const T* out) {
  std::string error;
  if (!camera.Check(&error)) {
    throw std::invalid_argument("backproject: invalid camera: " + error);
  }
  if (!options.Check(&error)) {
    throw std::invalid_argument("backproject: invalid options: " + error);
  }
  if (pano.data == nullptr || pano.height <= 0 || pano.width <= 0) {
    std::ostringstream msg;
    msg << "backproject: pano must be a non-empty image (got " << pano.height
        << "x" << pano.width << ")";
    throw std::invalid_argument(msg.str());
  }
  if (pano.channels != 1 && pano.channels != 3 && pano.channels != 4) {
    std::ostringstream msg;
    msg << "backproject: pano must have 1, 3 or 4 channels (got "
        << pano.channels << ")";
    throw std::invalid_argument(msg.str());
  }
  if (out == nullptr) {
    throw std::invalid_argument("backproject: out must not be null");
  }
}

template <typename T>
void BackprojectImpl(const ImageView<T>& pano, const Camera& camera,
                     const BackprojectOptions& options, T* out) {
  CheckInputs(pano, camera, options, out);

  const Eigen::Matrix3d enu_from_cam = EnuFromVirtualCam(
      options.heading_deg, options.pitch_deg, options.roll_deg);
  const Eigen::Vector3d step = enu_from_cam.col(0) / camera.fx;
  const Eigen::Vector3d base0 = enu_from_cam.col(2) - step * camera.cx;
  const Eigen::Vector3d row_step = enu_from_cam.col(1) / camera.fy;
  const float step_f[3] = {static_cast<float>(step.x()),
                           static_cast<float>(step.y()),
                           static_cast<float>(step.z())};

  const double pw = pano.width;
  const double ph = pano.height;
  // u = az * W / 2pi + W/2 - 0.5 - pano_heading / 360 * W, the constant part
  // reduced into [0, W) in double precision.
  double u_offset = 0.5 * pw - 0.5 - options.pano_heading_deg / 360.0 * pw;
  u_offset -= pw * std::floor(u_offset / pw);
  const float u_scale = static_cast<float>(pw / (2.0 * M_PI));
  const float v_scale = static_cast<float>(ph / M_PI);
  const float v_offset = static_cast<float>(0.5 * ph - 0.5);

  GatherFn<T> gather = nullptr;
  switch (pano.channels) {
    case 1: gather = PickGather<T, 1>(pano); break;
    case 3: gather = PickGather<T, 3>(pano); break;
    default: gather = PickGather<T, 4>(pano); break;
  }

  const int width = camera.width;
  const int height = camera.height;
  const int num_threads =
      options.num_threads > 0 ? options.num_threads : omp_get_max_threads();
  const std::ptrdiff_t out_row = static_cast<std::ptrdiff_t>(width) *
                                 pano.channels;
#pragma omp parallel num_threads(num_threads)
  {
    std::vector<float> u(width);
    std::vector<float> v(width);
#pragma omp for schedule(dynamic, 8)
    for (int y = 0; y < height; ++y) {
      const Eigen::Vector3d base = base0 + row_step * (y - camera.cy);
      const float base_f[3] = {static_cast<float>(base.x()),
                               static_cast<float>(base.y()),
                               static_cast<float>(base.z())};
      RowCoords(base_f, step_f, width, u_scale, static_cast<float>(u_offset),
                v_scale, v_offset, static_cast<float>(pw), u.data(),
                v.data());
      gather(pano, u.data(), v.data(), width, out + y * out_row);
    }
  }
}

}  // namespace

bool BackprojectOptions::Check(std::string* error) const {
  const auto fail = [error](const std::string& message) {
    if (error != nullptr) *error = message;
    return false;
  };
  const struct {
    const char* name;
    double value;
  } angles[] = {{"heading_deg", heading_deg},
                {"pitch_deg", pitch_deg},
                {"roll_deg", roll_deg},
                {"pano_heading_deg", pano_heading_deg}};
  for (const auto& angle : angles) {
    if (!std::isfinite(angle.value)) {
      std::ostringstream msg;
      msg << angle.name << " must be finite (got " << angle.value << ")";
      return fail(msg.str());
    }
  }
  if (num_threads < 0) {
    std::ostringstream msg;
    msg << "num_threads must be >= 0 (got " << num_threads << ")";
    return fail(msg.str());
  }
  return true;
}

Eigen::Matrix3d EnuFromVirtualCam(double heading_deg, double pitch_deg,
                                  double roll_deg) {
  const double h = heading_deg * kDegToRad;
  const double p = pitch_deg * kDegToRad;
  const double r = roll_deg * kDegToRad;
  const Eigen::Vector3d right(std::cos(h), -std::sin(h), 0.0);
  const Eigen::Vector3d forward(std::sin(h) * std::cos(p),
                                std::cos(h) * std::cos(p), std::sin(p));
  const Eigen::Vector3d down = -right.cross(forward);
  Eigen::Matrix3d enu_from_level;
  enu_from_level << right, down, forward;
  Eigen::Matrix3d roll;
  roll << std::cos(r), -std::sin(r), 0.0,  //
      std::sin(r), std::cos(r), 0.0,       //
      0.0, 0.0, 1.0;
  return enu_from_level * roll;
}

Eigen::Vector2d PanoPixelFromEnuDirection(const Eigen::Vector3d& dir_enu,
                                          int pano_width, int pano_height,
                                          double pano_heading_deg) {
  const double azimuth_deg = std::atan2(dir_enu.x(), dir_enu.y()) * kRadToDeg;
  const double elevation_deg =
      std::atan2(dir_enu.z(), std::hypot(dir_enu.x(), dir_enu.y())) *
      kRadToDeg;
  double rel = azimuth_deg - pano_heading_deg;
  rel -= 360.0 * std::floor((rel + 180.0) / 360.0);
  return Eigen::Vector2d(rel / 360.0 * pano_width + 0.5 * pano_width - 0.5,
                         (90.0 - elevation_deg) / 180.0 * pano_height - 0.5);
}

Eigen::Vector3d EnuDirectionFromPanoPixel(const Eigen::Vector2d& uv,
                                          int pano_width, int pano_height,
                                          double pano_heading_deg) {
  const double azimuth =
      ((uv.x() + 0.5 - 0.5 * pano_width) / pano_width * 360.0 +
       pano_heading_deg) *
      kDegToRad;
  const double elevation =
      (90.0 - (uv.y() + 0.5) / pano_height * 180.0) * kDegToRad;
  return Eigen::Vector3d(std::cos(elevation) * std::sin(azimuth),
                         std::cos(elevation) * std::cos(azimuth),
                         std::sin(elevation));
}

void Backproject(const ImageView<std::uint8_t>& pano, const Camera& camera,
                 const BackprojectOptions& options, std::uint8_t* out) {
  BackprojectImpl(pano, camera, options, out);
}

void Backproject(const ImageView<float>& pano, const Camera& camera,
                 const BackprojectOptions& options, float* out) {
  BackprojectImpl(pano, camera, options, out);
}

}  // namespace gsvloc
