// Google Benchmark microbenchmarks of the back-projection kernel.
//
//   build/bench/backproject_bench --benchmark_min_time=0.2
//
// Each iteration renders with a new pose, so nothing can be cached between
// calls. Arguments: panorama width, output width, threads.
#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "gsvloc/backproject.h"

namespace gsvloc {
namespace {

const std::vector<std::uint8_t>& Pano(int width) {
  static std::vector<std::uint8_t> pano;
  static int cached_width = 0;
  if (cached_width != width) {
    const int height = width / 2;
    pano.resize(static_cast<size_t>(width) * height * 3);
    std::mt19937 rng(1);
    for (auto& p : pano) p = static_cast<std::uint8_t>(rng() & 0xff);
    cached_width = width;
  }
  return pano;
}

void BM_Backproject(benchmark::State& state) {
  const int pano_width = static_cast<int>(state.range(0));
  const int pano_height = pano_width / 2;
  const int out_width = static_cast<int>(state.range(1));
  const int out_height = out_width * 9 / 16;
  const auto& pano = Pano(pano_width);
  const auto view =
      ImageView<std::uint8_t>::Packed(pano.data(), pano_height, pano_width, 3);
  const Camera camera = Camera::FromFov(90.0, out_width, out_height);
  std::vector<std::uint8_t> out(static_cast<size_t>(out_width) * out_height * 3);
  BackprojectOptions options;
  options.num_threads = static_cast<int>(state.range(2));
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
  state.counters["threads"] = options.num_threads;
}

BENCHMARK(BM_Backproject)
    ->ArgNames({"pano_w", "out_w", "threads"})
    ->Args({6656, 1920, 1})
    ->Args({6656, 1920, 2})
    ->Args({2048, 640, 1})
    ->Args({2048, 640, 2})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace gsvloc

BENCHMARK_MAIN();
