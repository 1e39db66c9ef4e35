// Python bindings of gsvloc/kvld.h: gsvloc.KvldPyramid, gsvloc.KvldOptions,
// gsvloc.KvldResult and kvld_filter.
#include "bindings.h"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cstdint>
#include <memory>

#include "gsvloc/features.h"
#include "gsvloc/kvld.h"

#include "helpers.h"

namespace gsvloc {
namespace bindings {

void BindKvld(py::module_& m) {
  py::class_<gsvloc::KvldPyramid, std::shared_ptr<gsvloc::KvldPyramid>>(m, "KvldPyramid", R"doc(
The gradient pyramid K-VLD samples, built once per image and reusable.

A panorama view matched against many frames builds its pyramid once.

Args:
    image: HxW or HxWxC (C = 1, 3 BGR, 4 BGRA) uint8 image; grey levels on
        the 0-255 scale.
)doc")
      .def(py::init([](const py::object& image_obj, int num_threads) {
             const auto image = PackedImage(image_obj, "KvldPyramid", "image");
             const auto view = PackedView(image);
             py::gil_scoped_release release;
             return std::make_shared<gsvloc::KvldPyramid>(view, num_threads);
           }),
           py::arg("image"), py::kw_only(), py::arg("num_threads") = 0)
      .def_property_readonly("width", &gsvloc::KvldPyramid::width)
      .def_property_readonly("height", &gsvloc::KvldPyramid::height)
      .def_property_readonly("num_levels", &gsvloc::KvldPyramid::num_levels)
      .def_property_readonly("memory_bytes", &gsvloc::KvldPyramid::memory_bytes);

  BindOptions<gsvloc::KvldOptions>(m, "KvldOptions", R"doc(
K-VLD parameters, with the reference implementation's defaults.

Build from keyword arguments or a dict: KvldOptions(k=2) or
KvldOptions(**values). An unknown key raises TypeError naming the closest
field; check() raises ValueError on an invalid value. Each field's docstring
says what it does.
)doc")
      .def_readwrite("inlier_rate", &gsvloc::KvldOptions::inlier_rate,
                     "Expected inlier rate in (0, 1]; sets each image's neighbourhood range R = sqrt(3 W H / (pi * "
                     "inlier_rate * n)), px, n = min(its keypoints, the matches).")
      .def_readwrite("k", &gsvloc::KvldOptions::k,
                     "gvld-consistent neighbours a match needs (>= 1).")
      .def_readwrite("vld_threshold", &gsvloc::KvldOptions::vld_threshold,
                     "VLD distance under which two matches are VLD-consistent (distances are about 0..2; 128 marks a"
                     " rejected VLD).")
      .def_readwrite("geometric_threshold", &gsvloc::KvldOptions::geometric_threshold,
                     "Relative geometric error (error / vector length) under which two matches are geometrically "
                     "consistent.")
      .def_readwrite("min_dist_px", &gsvloc::KvldOptions::min_dist_px,
                     "Two matches are neighbours only if their keypoints are further apart than this in both images,"
                     " pixels.")
      .def_readwrite("max_connection", &gsvloc::KvldOptions::max_connection,
                     "At most this many consistent neighbours are counted per match, the nearest ones (>= k).")
      .def_readwrite("max_contrast", &gsvloc::KvldOptions::max_contrast,
                     "A VLD whose contrast (grey levels per level pixel of segment length) is above this, or <= 0, "
                     "is rejected.")
      .def_readwrite("rescore_fraction", &gsvloc::KvldOptions::rescore_fraction,
                     "Re-scoring: a match is dropped when fewer than this fraction of its neighbours are under "
                     "geometric_threshold and their mean error exceeds rescore_mean.")
      .def_readwrite("rescore_mean", &gsvloc::KvldOptions::rescore_mean,
                     "Re-scoring: the mean relative geometric error over the neighbours above which a match may be "
                     "dropped.")
      .def_readwrite("geometric_verification", &gsvloc::KvldOptions::geometric_verification,
                     "Gate VLDs by geometric consistency and re-score by geometry (the reference's geometry flag); "
                     "off: purely photometric.")
      .def_readwrite("unique_match", &gsvloc::KvldOptions::unique_match,
                     "Resolve matches that share a point (the reference's uniqueMatch).")
      .def_readwrite("retry", &gsvloc::KvldOptions::retry,
                     "While the kept fraction is under the pass's inlier rate, run again with the rate halved and k "
                     "= min(k, 2).")
      .def_readwrite("max_retries", &gsvloc::KvldOptions::max_retries,
                     "At most this many reruns (the reference's loop: 4).")
      .def_readwrite("count_all_neighbours", &gsvloc::KvldOptions::count_all_neighbours,
                     "Count every match's consistent neighbours up to max_connection, as the reference reports them "
                     "(2-4x the VLD work; the kept set is the same).")
      .def_readwrite("max_matches_per_feature", &gsvloc::KvldOptions::max_matches_per_feature,
                     "A feature of either image takes part in at most this many matches (its first ones, in input "
                     "order); the later ones are not kept. Bounds the graph's cost on many-to-many matches.")
      .def_readwrite("num_threads", &gsvloc::KvldOptions::num_threads,
                     "Worker threads; 0 uses OpenMP's default. Results do not depend on it.");

  py::class_<gsvloc::KvldResult>(m, "KvldResult", R"doc(
What K-VLD kept.

Convention:
    kept: (M,) bool per input match. consistent_neighbours: (M,) int32, the
    final count of gvld-consistent neighbours. score: (M,) float64 per match
    (see the C++ header). passes, inlier_rate_used, k_used: the retries run.
    num_vlds: VLDs computed.
)doc")
      .def_property_readonly("kept", [](const gsvloc::KvldResult& r) {
        py::array_t<bool> out(static_cast<py::ssize_t>(r.kept.size()));
        std::transform(r.kept.begin(), r.kept.end(), out.mutable_data(), [](std::uint8_t v) { return v != 0; });
        return out;
      })
      .def_property_readonly("consistent_neighbours", [](const gsvloc::KvldResult& r) {
        return ArrayOf(r.consistent_neighbours, {static_cast<py::ssize_t>(r.consistent_neighbours.size())});
      })
      .def_property_readonly("score", [](const gsvloc::KvldResult& r) {
        return ArrayOf(r.score, {static_cast<py::ssize_t>(r.score.size())});
      })
      .def_readonly("passes", &gsvloc::KvldResult::passes)
      .def_readonly("inlier_rate_used", &gsvloc::KvldResult::inlier_rate_used)
      .def_readonly("k_used", &gsvloc::KvldResult::k_used)
      .def_readonly("num_vlds", &gsvloc::KvldResult::num_vlds)
      .def_property_readonly("num_kept", &gsvloc::KvldResult::num_kept);

  m.def("kvld_filter",
        [](const py::object& image_a, const py::object& image_b, const gsvloc::Features& a,
           const gsvloc::Features& b, const gsvloc::Matches& matches, const py::object& options_obj) {
          const auto pyramid = [](const py::object& image, const char* name) {
            if (py::isinstance<gsvloc::KvldPyramid>(image)) {
              // As a reference first: an instance made by __new__ is refused with TypeError
              // (class_guards.cc), where its holder's cast would raise a bare RuntimeError.
              static_cast<void>(image.cast<const gsvloc::KvldPyramid&>());
              return image.cast<std::shared_ptr<gsvloc::KvldPyramid>>();
            }
            const auto packed = PackedImage(image, "kvld_filter", name);
            const auto view = PackedView(packed);
            py::gil_scoped_release release;
            return std::make_shared<gsvloc::KvldPyramid>(view);
          };
          const auto options = OptionsFrom<gsvloc::KvldOptions>(options_obj, "kvld_filter", "KvldOptions");
          const auto pa = pyramid(image_a, "image_a");
          const auto pb = pyramid(image_b, "image_b");
          py::gil_scoped_release release;
          return gsvloc::KvldFilter(*pa, *pb, a, b, matches.indices, options);
        },
        py::arg("image_a"), py::arg("image_b"), py::arg("features_a"), py::arg("features_b"), py::arg("matches"),
        py::arg("options") = py::none(), R"doc(
K-VLD outlier rejection (Liu & Marlet, BMVC 2012) of putative matches.

Args:
    image_a, image_b: the two uint8 images (grey, BGR or BGRA), or their
        gsvloc.KvldPyramid built once for reuse.
    features_a, features_b: the gsvloc.Features the matches index.
    matches: gsvloc.Matches (e.g. from match_features).
    options: gsvloc.KvldOptions, a dict of its fields, or None for the
        reference defaults.

Returns:
    gsvloc.KvldResult; kept[i] says whether matches.indices[i] survives.
)doc");
}

}  // namespace bindings
}  // namespace gsvloc
