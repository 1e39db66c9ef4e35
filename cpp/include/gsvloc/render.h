// Ray-cast rendering of a textured planar scene into pinhole frames and
// equirectangular panoramas. The simulator builds a street scene from
// rectangles (ground, road markings, facades) and renders both kinds of image
// from it, so they agree geometrically by construction.
//
// Convention: ENU world (x east, y north, z up), metres. Pinhole cameras use
// OpenCV axes and enu_from_cam as in geometry.h; panoramas use the
// panorama convention of geometry.h. Images are 3-channel uint8 in the
// channel order of the textures (BGR when textures come from OpenCV).
#ifndef GSVLOC_RENDER_H_
#define GSVLOC_RENDER_H_

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "gsvloc/camera.h"
#include "gsvloc/geometry.h"
#include "gsvloc/image.h"

namespace gsvloc {

// A textured rectangle: the points origin + a * edge_u + b * edge_v for a, b in
// [0, 1]. edge_u and edge_v must be orthogonal and non-zero. The texture
// repeats repeat_u times along edge_u and repeat_v times along edge_v; texture
// column 0 is at a = 0 and texture row 0 at b = 1 (so with edge_v pointing up
// an image appears upright).
struct Quad {
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  Eigen::Vector3d edge_u = Eigen::Vector3d::UnitX();
  Eigen::Vector3d edge_v = Eigen::Vector3d::UnitY();
  int texture = 0;        // Index returned by Scene::AddTexture.
  double repeat_u = 1.0;  // Texture repeats along edge_u, > 0.
  double repeat_v = 1.0;  // Texture repeats along edge_v, > 0.
  double shade = 1.0;     // Brightness factor in [0, 4], e.g. sun shading.
};
// Coplanar quads would fight over which one is seen: lift markings a little
// (a centimetre) above the surface they lie on instead.

struct RenderOptions {
  int num_threads = 0;  // 0 uses the OpenMP default (OMP_NUM_THREADS).
  bool Check(std::string* error) const;
};

// Result of casting one ray: distance along the unit ray (infinity for the
// sky) and the quad hit (-1 for the sky).
struct RayHit {
  double distance_m;
  int quad;
};

class Scene {
 public:
  Scene();
  ~Scene();
  Scene(Scene&&) noexcept;
  Scene& operator=(Scene&&) noexcept;

  // Adds a texture from a 3-channel uint8 image (copied; mipmaps are built
  // here). Returns its index. Throws std::invalid_argument on an empty or
  // non-3-channel image.
  int AddTexture(const ImageView<std::uint8_t>& image);
  // Adds a rectangle; returns its index. Throws std::invalid_argument on
  // degenerate or non-orthogonal edges, non-finite values or an unknown
  // texture.
  int AddQuad(const Quad& quad);
  // Sky colours at the zenith and at the horizon (and below it).
  void SetSky(const Eigen::Vector3d& zenith, const Eigen::Vector3d& horizon);

  int num_quads() const;
  int num_textures() const;

  // Renders a pinhole frame into `out` (camera.height x camera.width x 3) and,
  // when depth_m is not null, the distance along each pixel's ray to the
  // surface (camera.height x camera.width, infinity for the sky).
  void RenderPinhole(const Camera& camera, const Eigen::Matrix3d& enu_from_cam,
                     const Eigen::Vector3d& center_enu,
                     const RenderOptions& options, std::uint8_t* out,
                     float* depth_m = nullptr) const;

  // Renders an equirectangular panorama (height x width x 3) seen from
  // center_enu whose centre column looks along heading_deg; pitch and roll
  // tilt the panorama sphere as EnuFromPano() says.
  void RenderPanorama(int width, int height, const Eigen::Vector3d& center_enu,
                      double heading_deg, double pitch_deg, double roll_deg,
                      const RenderOptions& options, std::uint8_t* out,
                      float* depth_m = nullptr) const;

  // Casts one ray (direction need not be unit length).
  RayHit Intersect(const Eigen::Vector3d& origin,
                   const Eigen::Vector3d& direction) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace gsvloc

#endif  // GSVLOC_RENDER_H_
