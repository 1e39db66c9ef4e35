// Python bindings of gsvloc/render.h: gsvloc.Scene, the simulator's ray caster.
#include "bindings.h"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cstdint>
#include <stdexcept>

#include <Eigen/Core>

#include "gsvloc/camera.h"
#include "gsvloc/image.h"
#include "gsvloc/render.h"

#include "helpers.h"

namespace gsvloc {
namespace bindings {
namespace {

// A 3-channel uint8 image view of `image` for Scene.add_texture.
ImageView<std::uint8_t> TextureView(const py::array& image) {
  if (!image.dtype().equal(py::dtype::of<std::uint8_t>()) || image.ndim() != 3 ||
      image.shape(2) != 3 || image.shape(0) == 0 || image.shape(1) == 0 ||
      image.shape(0) > kMaxSidePx || image.shape(1) > kMaxSidePx) {
    throw std::invalid_argument(
        "Scene.add_texture: image must be a non-empty HxWx3 uint8 array, sides at most 65536 (got " +
        DescribeArray(image) + ")");
  }
  return ViewOf<std::uint8_t>(image);
}

// Renders with the GIL released into a new HxWx3 image and, when asked, an
// HxW float32 depth map; returns the image or (image, depth).
template <typename RenderFn>
py::object RenderImage(int width, int height, bool with_depth,
                       RenderFn&& render) {
  py::array_t<std::uint8_t> image(
      {py::ssize_t{height}, py::ssize_t{width}, py::ssize_t{3}});
  py::array_t<float> depth;
  if (with_depth) depth = py::array_t<float>({py::ssize_t{height}, py::ssize_t{width}});
  std::uint8_t* image_data = image.mutable_data();
  float* depth_data = with_depth ? depth.mutable_data() : nullptr;
  {
    py::gil_scoped_release release;
    render(image_data, depth_data);
  }
  if (with_depth) return py::make_tuple(image, depth);
  return std::move(image);
}

}  // namespace

void BindRender(py::module_& m) {
  py::class_<gsvloc::Scene>(m, "Scene", R"doc(
A textured planar scene rendered by ray casting (C++, OpenMP).

The simulator builds street scenes from rectangles (ground, road markings,
facades) and renders pinhole frames and equirectangular panoramas from the
same scene, so that both agree geometrically.

Convention:
    ENU world (x east, y north, z up), metres. A quad is the set
    origin + a * edge_u + b * edge_v, a, b in [0, 1], with orthogonal edges;
    its texture repeats repeat_u times along edge_u and repeat_v times along
    edge_v, texture column 0 at a = 0 and row 0 at b = 1 (edge_v pointing up
    shows an image upright). Images are HxWx3 uint8 in the textures' channel
    order. Depth maps are float32 distances along each pixel's ray (metres,
    inf for the sky). Pinhole rendering takes enu_from_cam in OpenCV camera
    axes; panoramas follow docs/conventions.md.
)doc")
      .def(py::init<>())
      .def("add_texture",
           [](gsvloc::Scene& scene, const py::array& image) {
             return scene.AddTexture(TextureView(image));
           },
           py::arg("image"),
           "Add an HxWx3 uint8 texture (copied, mipmapped); returns its index.")
      .def("add_quad",
           [](gsvloc::Scene& scene, const Eigen::Vector3d& origin,
              const Eigen::Vector3d& edge_u, const Eigen::Vector3d& edge_v,
              int texture, double repeat_u, double repeat_v, double shade) {
             gsvloc::Quad quad;
             quad.origin = origin;
             quad.edge_u = edge_u;
             quad.edge_v = edge_v;
             quad.texture = texture;
             quad.repeat_u = repeat_u;
             quad.repeat_v = repeat_v;
             quad.shade = shade;
             return scene.AddQuad(quad);
           },
           py::arg("origin"), py::arg("edge_u"), py::arg("edge_v"),
           py::arg("texture"), py::arg("repeat_u") = 1.0,
           py::arg("repeat_v") = 1.0, py::arg("shade") = 1.0,
           "Add a textured rectangle (ENU metres); returns its index.")
      .def("set_sky", &gsvloc::Scene::SetSky, py::arg("zenith"),
           py::arg("horizon"),
           "Sky colours (3 values in [0, 255], the textures' channel order).")
      .def_property_readonly("num_quads", &gsvloc::Scene::num_quads)
      .def_property_readonly("num_textures", &gsvloc::Scene::num_textures)
      .def("render_pinhole",
           [](const gsvloc::Scene& scene, const Camera& camera,
              const Eigen::Matrix3d& enu_from_cam,
              const Eigen::Vector3d& center_enu, bool depth, int num_threads) {
             gsvloc::RenderOptions options;
             options.num_threads = num_threads;
             return RenderImage(
                 camera.width, camera.height, depth,
                 [&](std::uint8_t* image, float* depth_m) {
                   scene.RenderPinhole(camera, enu_from_cam, center_enu,
                                       options, image, depth_m);
                 });
           },
           py::arg("camera"), py::arg("enu_from_cam"), py::arg("center_enu"),
           py::kw_only(), py::arg("depth") = false, py::arg("num_threads") = 0,
           R"doc(
Render a pinhole frame seen from center_enu with rotation enu_from_cam.

Returns:
    (H, W, 3) uint8 image, or (image, depth) with depth (H, W) float32 metres
    along each ray when depth=True. The GIL is released while rendering.
)doc")
      .def("render_panorama",
           [](const gsvloc::Scene& scene, int width, int height,
              const Eigen::Vector3d& center_enu, double heading_deg,
              double pitch_deg, double roll_deg, bool depth, int num_threads) {
             gsvloc::RenderOptions options;
             options.num_threads = num_threads;
             if (width <= 0 || height <= 0) {
               throw std::invalid_argument(
                   "Scene.render_panorama: width and height must be positive");
             }
             return RenderImage(
                 width, height, depth, [&](std::uint8_t* image, float* depth_m) {
                   scene.RenderPanorama(width, height, center_enu, heading_deg,
                                        pitch_deg, roll_deg, options, image,
                                        depth_m);
                 });
           },
           py::arg("width"), py::arg("height"), py::arg("center_enu"),
           py::arg("heading_deg") = 0.0, py::arg("pitch_deg") = 0.0,
           py::arg("roll_deg") = 0.0, py::kw_only(), py::arg("depth") = false,
           py::arg("num_threads") = 0, R"doc(
Render an equirectangular panorama seen from center_enu.

Its centre column looks along heading_deg; pitch_deg and roll_deg tilt the
sphere as enu_from_pano() says.

Returns:
    (height, width, 3) uint8 image, or (image, depth) when depth=True.
)doc")
      .def("intersect",
           [](const gsvloc::Scene& scene, const py::object& origins_obj,
              const py::object& dirs_obj) {
             const auto origins = RowsArray::ensure(origins_obj);
             const auto dirs = RowsArray::ensure(dirs_obj);
             if (!origins || !dirs || origins.ndim() != 2 || dirs.ndim() != 2 ||
                 origins.shape(1) != 3 || dirs.shape(1) != 3 ||
                 origins.shape(0) != dirs.shape(0)) {
               throw std::invalid_argument(
                   "Scene.intersect: origins and directions must be (N, 3) "
                   "float arrays of equal length");
             }
             const py::ssize_t n = origins.shape(0);
             py::array_t<double> distance(n);
             py::array_t<int> quad(n);
             for (py::ssize_t i = 0; i < n; ++i) {
               const gsvloc::RayHit hit = scene.Intersect(
                   Eigen::Map<const Eigen::Vector3d>(origins.data() + 3 * i),
                   Eigen::Map<const Eigen::Vector3d>(dirs.data() + 3 * i));
               distance.mutable_data()[i] = hit.distance_m;
               quad.mutable_data()[i] = hit.quad;
             }
             return py::make_tuple(distance, quad);
           },
           py::arg("origins"), py::arg("directions"), R"doc(
Cast rays; returns (distance_m (N,), quad (N,)), inf and -1 for the sky.
)doc");
}

}  // namespace bindings
}  // namespace gsvloc
