// Google Benchmark microbenchmarks of the ray-cast renderer on a street-like
// scene: a ground, a 1 km road in 20 m pieces with dashes, and a row of
// buildings (front and two side walls) on both sides.
//
//   build/bench/render_bench --benchmark_min_time=0.2
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <vector>

#include "gsvloc/render.h"

namespace gsvloc {
namespace {

int Texture(Scene* scene, int size, std::mt19937* rng) {
  std::vector<std::uint8_t> pixels(static_cast<size_t>(size) * size * 3);
  for (auto& p : pixels) p = static_cast<std::uint8_t>((*rng)() & 0xff);
  return scene->AddTexture(ImageView<std::uint8_t>::Packed(pixels.data(), size, size, 3));
}

const Scene& Street() {
  static Scene* scene = [] {
    auto* s = new Scene();
    std::mt19937 rng(1);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    const int ground = Texture(s, 256, &rng);
    const int facade = Texture(s, 256, &rng);
    const auto quad = [&](Eigen::Vector3d o, Eigen::Vector3d eu, Eigen::Vector3d ev, int tex) {
      Quad q;
      q.origin = o;
      q.edge_u = eu;
      q.edge_v = ev;
      q.texture = tex;
      q.repeat_u = std::max(1.0, eu.norm() / 4);
      q.repeat_v = std::max(1.0, ev.norm() / 4);
      s->AddQuad(q);
    };
    quad({-200, -200, 0}, {400, 0, 0}, {0, 1400, 0}, ground);
    for (double y = 0; y < 1000; y += 20) {
      quad({-4, y, 0.005}, {0, 20, 0}, {8, 0, 0}, ground);      // road
      quad({-7, y, 0.007}, {0, 20, 0}, {3, 0, 0}, ground);      // sidewalks
      quad({4, y, 0.007}, {0, 20, 0}, {3, 0, 0}, ground);
      quad({-0.075, y, 0.012}, {0, 3, 0}, {0.15, 0, 0}, ground);  // dash
    }
    for (const double side : {-1.0, 1.0}) {
      for (double y = 0; y < 1000;) {
        const double w = 8 + 16 * u(rng), h = 6 + 24 * u(rng), d = 10;
        const double x = side * (7 + 3 * u(rng));
        quad({x, y, 0}, {0, w, 0}, {0, 0, h}, facade);
        quad({x, y, 0}, {side * d, 0, 0}, {0, 0, h}, facade);
        quad({x, y + w, 0}, {side * d, 0, 0}, {0, 0, h}, facade);
        y += w + 2 * u(rng);
      }
    }
    return s;
  }();
  return *scene;
}

void BM_RenderFrame(benchmark::State& state) {
  const Scene& scene = Street();
  const Camera camera = Camera::FromFov(60.0, 640, 480);
  std::vector<std::uint8_t> out(640 * 480 * 3);
  RenderOptions options;
  options.num_threads = static_cast<int>(state.range(0));
  double y = 50;
  for (auto _ : state) {
    y = y > 900 ? 50 : y + 7.3;
    scene.RenderPinhole(camera, EnuFromVirtualCam(3.0, -2.0, 0.0), {1.5, y, 1.3}, options, out.data());
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(state.iterations() * 640 * 480);
}
BENCHMARK(BM_RenderFrame)->ArgNames({"threads"})->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_RenderPanorama(benchmark::State& state) {
  const Scene& scene = Street();
  const int width = static_cast<int>(state.range(0));
  std::vector<std::uint8_t> out(static_cast<size_t>(width) * width / 2 * 3);
  RenderOptions options;
  options.num_threads = static_cast<int>(state.range(1));
  double y = 50;
  for (auto _ : state) {
    y = y > 900 ? 50 : y + 10;
    scene.RenderPanorama(width, width / 2, {-1.0, y, 2.5}, 0.0, 0.0, 0.0, options, out.data());
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(state.iterations() * width * width / 2);
}
BENCHMARK(BM_RenderPanorama)
    ->ArgNames({"width", "threads"})
    ->Args({2048, 1})
    ->Args({2048, 2})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace gsvloc

BENCHMARK_MAIN();
