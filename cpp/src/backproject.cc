#include "gsvloc/backproject.h"

#include "fast_math.h"
#include "gsvloc/threads.h"

#include <omp.h>

#if defined(__SSE2__)
#include <immintrin.h>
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

using internal::FastAtan2;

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
    const float vf = v_offset - FastAtan2(up, horiz) * v_scale;
    // Comparisons are false for NaN: a non-finite ray samples pixel (0, 0)
    // instead of reading outside the panorama.
    u[x] = uf >= 0.0f && uf < pano_width ? uf : 0.0f;
    v[x] = vf >= -1.0f && vf <= 2.0f * v_offset + 2.0f ? vf : 0.0f;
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

// Per-thread buffers for one output row.
struct RowScratch {
  explicit RowScratch(int width)
      : u(width), v(width), offset(width), dx(width), dy(width) {}
  std::vector<float> u, v;  // Panorama coordinates; weights after RowTaps.
  std::vector<std::int32_t> offset, dx, dy;  // See RowTaps.
};

// Bilinear gather of one output row, any type, channel count and strides.
// kPacked means col_stride == C and channel_stride == 1, which lets the
// compiler fold the address arithmetic.
template <typename T, int C, bool kPacked>
void GatherRow(const ImageView<T>& pano, RowScratch& row, int width, T* out) {
  const std::ptrdiff_t cs = kPacked ? C : pano.col_stride;
  const std::ptrdiff_t chs = kPacked ? 1 : pano.channel_stride;
  for (int x = 0; x < width; ++x) {
    const Taps t = TapsAt(pano, row.u[x], row.v[x]);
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

// TapsAt for a whole row of a packed panorama, vectorised. Replaces u and v
// by the weights ax and ay, and writes, in elements from pano.data: offset of
// the top-left tap, dx from the left to the right tap (C, or -(W - 1) * C at
// the seam) and dy from the top to the bottom row (row_stride, or 0 at the
// clamped edges). The caller ensures every offset fits in int32.
__attribute__((target_clones("arch=x86-64-v3", "default"))) void RowTaps(
    int width, int pano_width, int pano_height, int channels, int row_stride,
    float* __restrict u, float* __restrict v, std::int32_t* __restrict offset,
    std::int32_t* __restrict dx, std::int32_t* __restrict dy) {
  const std::int32_t seam_dx = (1 - pano_width) * channels;
#pragma omp simd
  for (int x = 0; x < width; ++x) {
    std::int32_t x0 = static_cast<std::int32_t>(u[x]);  // u >= 0: floors
    x0 = x0 < pano_width - 1 ? x0 : pano_width - 1;
    const float v1 = v[x] + 1.0f;
    const std::int32_t y1 = static_cast<std::int32_t>(v1);  // v1 > 0
    std::int32_t y0 = y1 - 1;
    y0 = y0 < 0 ? 0 : y0;
    y0 = y0 < pano_height - 1 ? y0 : pano_height - 1;
    const std::int32_t y1c = y1 < pano_height - 1 ? y1 : pano_height - 1;
    u[x] = u[x] - static_cast<float>(x0);
    v[x] = v1 - static_cast<float>(y1);
    offset[x] = y0 * row_stride + x0 * channels;
    dx[x] = x0 == pano_width - 1 ? seam_dx : channels;
    dy[x] = (y1c - y0) * row_stride;
  }
}

// The packed uint8 layout that the SIMD gathers handle.
struct PackedU8 {
  const std::uint8_t* data;
  // Offsets up to this one may start an 8-byte read that stays inside the
  // panorama's memory.
  std::int32_t max_wide_offset;
};

// Whether RowTaps' int32 offsets can address every pixel of `pano`.
bool FitsInt32(const ImageView<std::uint8_t>& pano) {
  const double span = std::abs(static_cast<double>(pano.row_stride)) *
                          pano.height +
                      static_cast<double>(pano.width) * pano.channels + 16.0;
  return span < 2147483647.0;
}

PackedU8 MakePackedU8(const ImageView<std::uint8_t>& pano) {
  const std::ptrdiff_t top =
      pano.row_stride > 0 ? pano.row_stride * (pano.height - 1) : 0;
  const std::ptrdiff_t end =
      top + static_cast<std::ptrdiff_t>(pano.width) * pano.channels;
  return {pano.data, static_cast<std::int32_t>(end - 8)};
}

// C bytes of one pixel, assembled in a register (a short memcpy into a wider
// slot would stall on store forwarding). Never reads past the pixel.
template <int C>
inline std::uint32_t PixelBits(const std::uint8_t* p) {
  std::uint32_t bits;
  if constexpr (C == 4) {
    std::memcpy(&bits, p, 4);
  } else {
    std::uint16_t low;
    std::memcpy(&low, p, 2);
    bits = low | (static_cast<std::uint32_t>(p[2]) << 16);
  }
  return bits;
}

template <int C>
inline void StorePixel(std::uint8_t* o, std::uint32_t bits) {
  if constexpr (C == 4) {
    std::memcpy(o, &bits, 4);
  } else {
    const std::uint16_t low = static_cast<std::uint16_t>(bits);
    std::memcpy(o, &low, 2);
    o[2] = static_cast<std::uint8_t>(bits >> 16);
  }
}

#if defined(__SSE2__)
template <int C>
inline __m128 PixelLanes(const std::uint8_t* p) {
  const __m128i zero = _mm_setzero_si128();
  __m128i lanes = _mm_cvtsi32_si128(static_cast<int>(PixelBits<C>(p)));
  lanes = _mm_unpacklo_epi8(lanes, zero);
  lanes = _mm_unpacklo_epi16(lanes, zero);
  return _mm_cvtepi32_ps(lanes);
}

// The last step of both SIMD gathers: top + ay * (bottom - top) per channel
// lane, rounded to nearest, saturated to uint8 and stored as C bytes.
template <int C>
inline void BlendRowsAndStore(__m128 top, __m128 bottom, float ay,
                              std::uint8_t* out) {
  const __m128 value =
      _mm_add_ps(top, _mm_mul_ps(_mm_set1_ps(ay), _mm_sub_ps(bottom, top)));
  __m128i bytes = _mm_cvttps_epi32(_mm_add_ps(value, _mm_set1_ps(0.5f)));
  bytes = _mm_packs_epi32(bytes, bytes);
  bytes = _mm_packus_epi16(bytes, bytes);
  StorePixel<C>(out, static_cast<std::uint32_t>(_mm_cvtsi128_si32(bytes)));
}

// Packed 3- and 4-channel uint8 after RowTaps: all channels of a pixel in the
// lanes of one SSE2 register. Same arithmetic as GatherRow.
template <int C>
void GatherPackedU8Sse2(const PackedU8& pano, const RowScratch& row, int width,
                        std::uint8_t* out) {
  for (int x = 0; x < width; ++x) {
    const std::uint8_t* p0 = pano.data + row.offset[x];
    const std::uint8_t* p1 = p0 + row.dy[x];
    const __m128 a = PixelLanes<C>(p0);
    const __m128 b = PixelLanes<C>(p0 + row.dx[x]);
    const __m128 d = PixelLanes<C>(p1);
    const __m128 e = PixelLanes<C>(p1 + row.dx[x]);
    const __m128 ax = _mm_set1_ps(row.u[x]);
    const __m128 top = _mm_add_ps(a, _mm_mul_ps(ax, _mm_sub_ps(b, a)));
    const __m128 bottom = _mm_add_ps(d, _mm_mul_ps(ax, _mm_sub_ps(e, d)));
    BlendRowsAndStore<C>(top, bottom, row.v[x],
                         out + static_cast<std::ptrdiff_t>(x) * C);
  }
}

// Left and right taps of one panorama row as 8 bytes: left pixel in bytes
// [0, C), right pixel in [C, 2C). One wide read where it stays inside the
// panorama and the pair does not straddle the seam.
template <int C>
__attribute__((target("avx2,fma"))) inline __m128i PairBytes(
    const PackedU8& pano, std::int32_t offset, std::int32_t dx) {
  const std::uint8_t* p = pano.data + offset;
  if (dx == C && offset <= pano.max_wide_offset) {
    return _mm_loadl_epi64(reinterpret_cast<const __m128i*>(p));
  }
  const std::uint64_t bits =
      PixelBits<C>(p) |
      (static_cast<std::uint64_t>(PixelBits<C>(p + dx)) << (8 * C));
  return _mm_cvtsi64_si128(static_cast<long long>(bits));
}

// Packed 3- and 4-channel uint8 after RowTaps on AVX2: both rows' taps in one
// register, top and bottom interpolated together. Same arithmetic as
// GatherRow up to the rounding of the intermediate sums.
template <int C>
__attribute__((target("avx2,fma"))) void GatherPackedU8Avx2(
    const PackedU8& pano, const RowScratch& row, int width,
    std::uint8_t* out) {
  // Bytes [top-left | bottom-left | top-right | bottom-right], each pixel
  // zero-padded to 4 lanes.
  constexpr char Z = static_cast<char>(0x80);
  const __m128i order =
      C == 4 ? _mm_setr_epi8(0, 1, 2, 3, 8, 9, 10, 11, 4, 5, 6, 7, 12, 13, 14,
                             15)
             : _mm_setr_epi8(0, 1, 2, Z, 8, 9, 10, Z, 3, 4, 5, Z, 11, 12, 13,
                             Z);
  for (int x = 0; x < width; ++x) {
    const std::int32_t offset = row.offset[x];
    const std::int32_t dx = row.dx[x];
    const __m128i top_pair = PairBytes<C>(pano, offset, dx);
    const __m128i bottom_pair = PairBytes<C>(pano, offset + row.dy[x], dx);
    const __m128i taps =
        _mm_shuffle_epi8(_mm_unpacklo_epi64(top_pair, bottom_pair), order);
    const __m256 left = _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(taps));
    const __m256 right = _mm256_cvtepi32_ps(
        _mm256_cvtepu8_epi32(_mm_unpackhi_epi64(taps, taps)));
    const __m256 ax = _mm256_set1_ps(row.u[x]);
    const __m256 rows =
        _mm256_add_ps(left, _mm256_mul_ps(ax, _mm256_sub_ps(right, left)));
    BlendRowsAndStore<C>(_mm256_castps256_ps128(rows),
                         _mm256_extractf128_ps(rows, 1), row.v[x],
                         out + static_cast<std::ptrdiff_t>(x) * C);
  }
}
#endif  // __SSE2__

template <typename T>
using GatherFn = void (*)(const ImageView<T>&, RowScratch&, int, T*);

// RowTaps followed by a SIMD gather, for packed 3- and 4-channel uint8.
template <int C, bool kAvx2>
void GatherRowPackedU8(const ImageView<std::uint8_t>& pano, RowScratch& row,
                       int width, std::uint8_t* out) {
  RowTaps(width, pano.width, pano.height, C,
          static_cast<int>(pano.row_stride), row.u.data(), row.v.data(),
          row.offset.data(), row.dx.data(), row.dy.data());
  const PackedU8 packed = MakePackedU8(pano);
#if defined(__SSE2__)
  if constexpr (kAvx2) {
    GatherPackedU8Avx2<C>(packed, row, width, out);
  } else {
    GatherPackedU8Sse2<C>(packed, row, width, out);
  }
#endif
}

bool CpuHasAvx2() {
#if defined(__x86_64__) || defined(__i386__)
  static const bool has =
      __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return has;
#else
  return false;
#endif
}

template <typename T, int C>
GatherFn<T> PickGather(const ImageView<T>& pano, BackprojectKernel kernel) {
  const bool packed = pano.col_stride == C && pano.channel_stride == 1;
#if defined(__SSE2__)
  if constexpr (std::is_same_v<T, std::uint8_t> && C >= 3) {
    if (packed && FitsInt32(pano)) {
      if (kernel == BackprojectKernel::kAvx2 ||
          (kernel == BackprojectKernel::kAuto && CpuHasAvx2())) {
        return &GatherRowPackedU8<C, true>;
      }
      if (kernel != BackprojectKernel::kPortable) {
        return &GatherRowPackedU8<C, false>;
      }
    }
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
    throw std::invalid_argument("backproject: " + error);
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
    case 1: gather = PickGather<T, 1>(pano, options.kernel); break;
    case 3: gather = PickGather<T, 3>(pano, options.kernel); break;
    default: gather = PickGather<T, 4>(pano, options.kernel); break;
  }

  const int width = camera.width;
  const int height = camera.height;
  const int num_threads = ResolveThreads(options.num_threads);
  const std::ptrdiff_t out_row = static_cast<std::ptrdiff_t>(width) *
                                 pano.channels;
  // Allocated here: an allocation failure inside the parallel region could
  // not be reported.
  std::vector<RowScratch> scratch(num_threads, RowScratch(width));
#pragma omp parallel num_threads(num_threads)
  {
    RowScratch& row = scratch[omp_get_thread_num()];
#pragma omp for schedule(dynamic, 8)
    for (int y = 0; y < height; ++y) {
      const Eigen::Vector3d base = base0 + row_step * (y - camera.cy);
      const float base_f[3] = {static_cast<float>(base.x()),
                               static_cast<float>(base.y()),
                               static_cast<float>(base.z())};
      RowCoords(base_f, step_f, width, u_scale, static_cast<float>(u_offset),
                v_scale, v_offset, static_cast<float>(pw), row.u.data(),
                row.v.data());
      gather(pano, row, width, out + y * out_row);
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
  if (num_threads < 0 || num_threads > kMaxThreads) {
    std::ostringstream msg;
    msg << "num_threads must be in [0, " << kMaxThreads << "] (got " << num_threads << ")";
    return fail(msg.str());
  }
  if (!KernelSupported(kernel)) {
    return fail("kernel is not supported by this CPU");
  }
  return true;
}

bool KernelSupported(BackprojectKernel kernel) {
  switch (kernel) {
    case BackprojectKernel::kAuto:
    case BackprojectKernel::kPortable:
      return true;
    case BackprojectKernel::kSse2:
#if defined(__SSE2__)
      return true;
#else
      return false;
#endif
    case BackprojectKernel::kAvx2:
#if defined(__SSE2__)
      return CpuHasAvx2();
#else
      return false;
#endif
  }
  return false;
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
