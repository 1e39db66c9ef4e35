// Google Benchmark microbenchmarks of the back-projection kernel.
//
//   build/bench/backproject_bench --benchmark_min_time=0.2
//
// Each iteration renders with a new pose, so nothing can be cached between
// calls. items_per_second counts output pixels.
#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdint>
#include <map>
#include <random>
#include <utility>
#include <vector>

#include "gsvloc/backproject.h"

namespace gsvloc {
namespace {

// A random width x width/2 panorama with `channels` channels, made once.
const std::vector<std::uint8_t>& Pano(int width, int channels) {
  static std::map<std::pair<int, int>, std::vector<std::uint8_t>> cache;
  auto& pano = cache[{width, channels}];
  if (pano.empty()) {
    pano.resize(static_cast<size_t>(width) * (width / 2) * channels);
    std::mt19937 rng(1);
    for (auto& p : pano) p = static_cast<std::uint8_t>(rng() & 0xff);
  }
  return pano;
}

void Render(benchmark::State& state, int pano_width, int out_width,
            int channels, int threads, BackprojectKernel kernel) {
  if (!KernelSupported(kernel)) {
    state.SkipWithError("kernel not supported by this CPU");
    return;
  }
  const int pano_height = pano_width / 2;
  const int out_height = out_width * 9 / 16;
  const auto& pano = Pano(pano_width, channels);
  const auto view = ImageView<std::uint8_t>::Packed(pano.data(), pano_height,
                                                    pano_width, channels);
  const Camera camera = Camera::FromFov(90.0, out_width, out_height);
  std::vector<std::uint8_t> out(static_cast<size_t>(out_width) * out_height *
                                channels);
  BackprojectOptions options;
  options.num_threads = threads;
  options.kernel = kernel;
  double heading = 0.0;
  for (auto _ : state) {
    heading += 7.3;  // a new pose on every call
    options.heading_deg = heading;
    options.pitch_deg = 5.0 * std::sin(heading);
    Backproject(view, camera, options, out.data());
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * out_width * out_height);
}

// The default kernel, BGR, at Street View scale and at the pipeline's size.
void BM_Backproject(benchmark::State& state) {
  Render(state, static_cast<int>(state.range(0)),
         static_cast<int>(state.range(1)), 3, static_cast<int>(state.range(2)),
         BackprojectKernel::kAuto);
}
BENCHMARK(BM_Backproject)
    ->ArgNames({"pano_w", "out_w", "threads"})
    ->Args({6656, 1920, 1})
    ->Args({6656, 1920, 2})
    ->Args({2048, 640, 1})
    ->Args({2048, 640, 2})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// Each gather implementation on one thread: 0 portable, 1 SSE2, 2 AVX2.
void BM_BackprojectKernel(benchmark::State& state) {
  const BackprojectKernel kernels[] = {BackprojectKernel::kPortable,
                                       BackprojectKernel::kSse2,
                                       BackprojectKernel::kAvx2};
  Render(state, 6656, 1920, static_cast<int>(state.range(1)), 1,
         kernels[state.range(0)]);
}
BENCHMARK(BM_BackprojectKernel)
    ->ArgNames({"kernel", "channels"})
    ->ArgsProduct({{0, 1, 2}, {3, 4}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// Greyscale (one channel, always the portable kernel).
void BM_BackprojectGray(benchmark::State& state) {
  Render(state, 6656, 1920, 1, static_cast<int>(state.range(0)),
         BackprojectKernel::kAuto);
}
BENCHMARK(BM_BackprojectGray)
    ->ArgNames({"threads"})
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace gsvloc

BENCHMARK_MAIN();
