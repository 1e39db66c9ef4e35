#include "gsvloc/render.h"

#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include <Eigen/Dense>
#include <gtest/gtest.h>

namespace gsvloc {
namespace {

int AddGreyTexture(Scene* scene, std::uint8_t value) {
  std::vector<std::uint8_t> pixels(4 * 4 * 3, value);
  return scene->AddTexture(ImageView<std::uint8_t>::Packed(pixels.data(), 4, 4, 3));
}

// Brute-force closest hit over a list of quads.
double BruteForce(const std::vector<Quad>& quads, const Eigen::Vector3d& o,
                  const Eigen::Vector3d& d, int* which) {
  double best = std::numeric_limits<double>::infinity();
  *which = -1;
  for (int i = 0; i < static_cast<int>(quads.size()); ++i) {
    const Quad& q = quads[i];
    const Eigen::Vector3d n = q.edge_u.cross(q.edge_v).normalized();
    const double denom = n.dot(d);
    if (std::abs(denom) < 1e-12) continue;
    const double t = n.dot(q.origin - o) / denom;
    if (t <= 1e-9 || t >= best) continue;
    const Eigen::Vector3d rel = o + t * d - q.origin;
    const double a = rel.dot(q.edge_u) / q.edge_u.squaredNorm();
    const double b = rel.dot(q.edge_v) / q.edge_v.squaredNorm();
    if (a < 0 || a > 1 || b < 0 || b > 1) continue;
    best = t;
    *which = i;
  }
  return best;
}

TEST(Scene, TreeAgreesWithBruteForce) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Scene scene;
  const int tex = AddGreyTexture(&scene, 128);
  std::vector<Quad> quads;
  // A ground that the tree keeps apart, and many random walls and tiles.
  Quad ground;
  ground.origin = {-500, -500, 0};
  ground.edge_u = {1000, 0, 0};
  ground.edge_v = {0, 1000, 0};
  quads.push_back(ground);
  for (int i = 0; i < 600; ++i) {
    Quad q;
    q.origin = {100 * u(rng), 100 * u(rng), 5 * (u(rng) + 1)};
    const double angle = M_PI * u(rng);
    q.edge_u = Eigen::Vector3d(std::cos(angle), std::sin(angle), 0) * (1 + 10 * (u(rng) + 1));
    q.edge_v = i % 3 == 0 ? Eigen::Vector3d(-std::sin(angle), std::cos(angle), 0) * 3.0
                          : Eigen::Vector3d(0, 0, 2 + 5 * (u(rng) + 1));
    q.texture = tex;
    quads.push_back(q);
  }
  for (const Quad& q : quads) scene.AddQuad(q);
  int agree = 0;
  for (int i = 0; i < 5000; ++i) {
    const Eigen::Vector3d o(80 * u(rng), 80 * u(rng), 1 + 3 * (u(rng) + 1));
    const Eigen::Vector3d d = Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized();
    int which;
    const double want = BruteForce(quads, o, d, &which);
    const RayHit hit = scene.Intersect(o, d);
    EXPECT_EQ(hit.quad, which) << i;
    if (std::isinf(want)) {
      EXPECT_TRUE(std::isinf(hit.distance_m));
    } else {
      EXPECT_NEAR(hit.distance_m, want, 1e-9 * (1 + want));
    }
    agree += hit.quad == which;
  }
  EXPECT_EQ(agree, 5000);
}

TEST(Scene, PinholeDepthMatchesTheGeometry) {
  Scene scene;
  const int tex = AddGreyTexture(&scene, 200);
  Quad wall;  // a wall 20 m north of the origin, facing south
  wall.origin = {-50, 20, -50};
  wall.edge_u = {100, 0, 0};
  wall.edge_v = {0, 0, 100};
  wall.texture = tex;
  scene.AddQuad(wall);
  const Camera camera = Camera::FromFov(60.0, 64, 48);
  std::vector<std::uint8_t> image(64 * 48 * 3);
  std::vector<float> depth(64 * 48);
  RenderOptions options;
  scene.RenderPinhole(camera, EnuFromVirtualCam(0, 0, 0), {0, 0, 1.3}, options,
                      image.data(), depth.data());
  for (int y = 0; y < 48; ++y) {
    for (int x = 0; x < 64; ++x) {
      const Eigen::Vector3d ray((x - camera.cx) / camera.fx, (y - camera.cy) / camera.fy, 1);
      EXPECT_NEAR(depth[y * 64 + x], 20.0 * ray.norm(), 1e-3);
      EXPECT_EQ(image[(y * 64 + x) * 3], 200);
    }
  }
}

TEST(Scene, PanoramaDirectionsFollowTheConvention) {
  Scene scene;
  const int tex = AddGreyTexture(&scene, 50);
  Quad wall;  // facing west, 10 m east of the camera
  wall.origin = {10, -1, 1};
  wall.edge_u = {0, 2, 0};
  wall.edge_v = {0, 0, 2};
  wall.texture = tex;
  scene.AddQuad(wall);
  const int w = 360, h = 180;
  std::vector<std::uint8_t> image(w * h * 3);
  std::vector<float> depth(w * h);
  RenderOptions options;
  // The panorama's centre looks east (heading 90), so the wall is at its centre.
  scene.RenderPanorama(w, h, {0, 0, 2}, 90.0, 0.0, 0.0, options, image.data(), depth.data());
  EXPECT_NEAR(depth[(h / 2) * w + w / 2], 10.0, 0.05);
  // With heading 0 it appears a quarter turn right of the centre.
  scene.RenderPanorama(w, h, {0, 0, 2}, 0.0, 0.0, 0.0, options, image.data(), depth.data());
  EXPECT_TRUE(std::isinf(depth[(h / 2) * w + w / 2]));
  EXPECT_NEAR(depth[(h / 2) * w + 3 * w / 4], 10.0, 0.05);
}

TEST(Scene, RejectsBadInput) {
  Scene scene;
  std::vector<std::uint8_t> two(4 * 4 * 2);
  EXPECT_THROW(scene.AddTexture(ImageView<std::uint8_t>::Packed(two.data(), 4, 4, 2)),
               std::invalid_argument);
  const int tex = AddGreyTexture(&scene, 1);
  Quad q;
  q.texture = tex + 1;
  EXPECT_THROW(scene.AddQuad(q), std::invalid_argument);
  q.texture = tex;
  q.edge_v = {1, 1, 0};  // not orthogonal to edge_u
  EXPECT_THROW(scene.AddQuad(q), std::invalid_argument);
  q.edge_v = {0, 1, 0};
  q.repeat_u = 0;
  EXPECT_THROW(scene.AddQuad(q), std::invalid_argument);
  q.repeat_u = 1;
  q.origin.x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(scene.AddQuad(q), std::invalid_argument);
  EXPECT_THROW(scene.Intersect({0, 0, 0}, {0, 0, 0}), std::invalid_argument);
}

}  // namespace
}  // namespace gsvloc
