// Python bindings of gsvloc/features.h: gsvloc.Features, gsvloc.Matches,
// extract_features and match_features.
#include "bindings.h"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>

#include "gsvloc/features.h"

#include "helpers.h"

namespace gsvloc {
namespace bindings {

void BindFeatures(py::module_& m) {
  py::class_<gsvloc::Features>(m, "Features", R"doc(
Keypoints and descriptors of one image.

Convention:
    xy: (N, 2) float32 OpenCV pixel coordinates (pixel centres at integers).
    scale: (N,) float32 SIFT scale in pixels (half of OpenCV's KeyPoint.size).
    orientation_rad: (N,) float32, OpenCV's KeyPoint.angle in radians (from
    the x axis towards y, clockwise on screen). response: (N,) float32.
    descriptors: (N, 128) float32. Arrays are copies.
)doc")
      .def(py::init([](const py::object& xy, const py::object& scale, const py::object& orientation_rad,
                       const py::object& response, const py::object& descriptors) {
             const py::ssize_t n = py::len(scale);
             gsvloc::Features f;
             f.xy = VectorOf<float>(xy, "Features", "xy", n, 2, "len(scale)");
             f.scale = VectorOf<float>(scale, "Features", "scale", n, 0, "len(scale)");
             f.orientation_rad =
                 VectorOf<float>(orientation_rad, "Features", "orientation_rad", n, 0, "len(scale)");
             f.response = VectorOf<float>(response, "Features", "response", n, 0, "len(scale)");
             f.descriptors = VectorOf<float>(descriptors, "Features", "descriptors", n, 128, "len(scale)");
             CheckOptions(f, "Features");
             return f;
           }),
           py::arg("xy"), py::arg("scale"), py::arg("orientation_rad"), py::arg("response"),
           py::arg("descriptors"), "Features from arrays (N taken from scale).")
      .def("__len__", &gsvloc::Features::size)
      .def_property_readonly("xy", [](const gsvloc::Features& f) {
        return ArrayOf(f.xy, {f.size(), 2});
      })
      .def_property_readonly("scale", [](const gsvloc::Features& f) { return ArrayOf(f.scale, {f.size()}); })
      .def_property_readonly("orientation_rad", [](const gsvloc::Features& f) {
        return ArrayOf(f.orientation_rad, {f.size()});
      })
      .def_property_readonly("response", [](const gsvloc::Features& f) {
        return ArrayOf(f.response, {f.size()});
      })
      .def_property_readonly("descriptors", [](const gsvloc::Features& f) {
        return ArrayOf(f.descriptors, {f.size(), 128});
      })
      .def("serialize", [](const gsvloc::Features& f) { return py::bytes(f.Serialize()); },
           "A byte string for the panorama store's feature cache (Features.deserialize reads it).")
      .def_static("deserialize", [](const py::bytes& data) {
        return gsvloc::Features::Deserialize(std::string(data));
      }, py::arg("data"))
      .def(py::pickle([](const gsvloc::Features& f) { return py::bytes(f.Serialize()); },
                      [](const py::bytes& data) { return gsvloc::Features::Deserialize(std::string(data)); }))
      .def("__repr__", [](const gsvloc::Features& f) {
        return "<gsvloc.Features with " + std::to_string(f.size()) + " keypoints>";
      });

  py::class_<gsvloc::Matches>(m, "Matches", R"doc(
Putative matches between two feature sets.

Convention:
    indices: (M, 2) int64, (index into features_a, index into features_b),
    sorted by the first column. distances: (M,) float32 L2 descriptor
    distances.
)doc")
      .def(py::init([](const py::object& indices_obj, const py::object& distances_obj) {
             const py::array raw = py::array::ensure(indices_obj);
             if (!raw || (raw.size() > 0 && raw.dtype().kind() != 'i' && raw.dtype().kind() != 'u')) {
               throw std::invalid_argument("Matches: indices must be an integer array of shape (M, 2)");
             }
             const auto idx = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>::ensure(raw);
             if (!idx || idx.ndim() != 2 || idx.shape(1) != 2) {
               throw std::invalid_argument("Matches: indices must have shape (M, 2) (got shape " +
                                           ShapeString(raw) + ")");
             }
             gsvloc::Matches matches;
             const auto dist =
                 VectorOf<float>(distances_obj, "Matches", "distances", idx.shape(0), 0, "len(indices)");
             for (py::ssize_t i = 0; i < idx.shape(0); ++i) {
               const std::int64_t ia = idx.at(i, 0), ib = idx.at(i, 1);
               if (ia < 0 || ib < 0 || ia > INT32_MAX || ib > INT32_MAX) {
                 std::ostringstream msg;
                 msg << "Matches: indices[" << i << "] = (" << ia << ", " << ib << ") must be in [0, 2**31)";
                 throw std::invalid_argument(msg.str());
               }
               matches.indices.emplace_back(static_cast<int>(ia), static_cast<int>(ib));
             }
             matches.distances = dist;
             return matches;
           }),
           py::arg("indices"), py::arg("distances"))
      .def("__len__", &gsvloc::Matches::size)
      .def_property_readonly("indices", [](const gsvloc::Matches& mm) {
        py::array_t<std::int64_t> out({static_cast<py::ssize_t>(mm.size()), py::ssize_t{2}});
        auto o = out.mutable_unchecked<2>();
        for (int i = 0; i < mm.size(); ++i) {
          o(i, 0) = mm.indices[i].first;
          o(i, 1) = mm.indices[i].second;
        }
        return out;
      })
      .def_property_readonly("distances", [](const gsvloc::Matches& mm) {
        return ArrayOf(mm.distances, {mm.size()});
      });

  BindOptions<gsvloc::SiftOptions>(m, "SiftOptions", R"doc(
Options of extract_features (OpenCV's SIFT), with Lowe's defaults.

Build from keyword arguments or a dict: SiftOptions(root_sift=True). An
unknown key raises TypeError naming the closest field; check() raises
ValueError on an invalid value. OpenCV's SIFT always doubles the image first.
)doc")
      .def_readwrite("max_features", &gsvloc::SiftOptions::max_features,
                     "Keep the strongest this many keypoints (by response); 0 keeps all.")
      .def_readwrite("num_octave_layers", &gsvloc::SiftOptions::num_octave_layers,
                     "Layers per octave (Lowe: 3).")
      .def_readwrite("contrast_threshold", &gsvloc::SiftOptions::contrast_threshold,
                     "Threshold on the DoG, images scaled to [0, 1] (Lowe: 0.04).")
      .def_readwrite("edge_threshold", &gsvloc::SiftOptions::edge_threshold,
                     "Limit of the principal-curvature ratio (Lowe: 10).")
      .def_readwrite("sigma", &gsvloc::SiftOptions::sigma, "Base blur of octave 0, pixels (1.6).")
      .def_readwrite("root_sift", &gsvloc::SiftOptions::root_sift,
                     "RootSIFT descriptors (L1-normalised, square-rooted; unit L2 norm), which match more "
                     "reliably under L2 (Arandjelovic and Zisserman, CVPR 2012).")
      .def_readwrite("num_threads", &gsvloc::SiftOptions::num_threads,
                     "1: the whole image in one pass (OpenCV's keypoints exactly). More, or 0 (OpenMP's default): "
                     "the image cut into that many strips across its longer side, one thread each, each reading "
                     "tile_overlap_px beyond its own part; keypoints near a cut may differ from the one pass'. "
                     "Either way OpenCV's own parallel loops run inside each pass, over the cores it sees.")
      .def_readwrite("tile_overlap_px", &gsvloc::SiftOptions::tile_overlap_px,
                     "Pixels each strip reads beyond its own part when num_threads > 1 (96).");

  BindOptions<gsvloc::MatchOptions>(m, "MatchOptions", R"doc(
Options of match_features: a FLANN kd-tree forest and Lowe's ratio test.

Build from keyword arguments or a dict: MatchOptions(ratio=0.8). An unknown
key raises TypeError naming the closest field; check() raises ValueError on
an invalid value.
)doc")
      .def_readwrite("ratio", &gsvloc::MatchOptions::ratio,
                     "Keep a match when its distance is below ratio times the second best's, in (0, 1].")
      .def_readwrite("cross_check", &gsvloc::MatchOptions::cross_check,
                     "Also require that the match is b's nearest neighbour in a (mutual best).")
      .def_readwrite("num_trees", &gsvloc::MatchOptions::num_trees, "FLANN randomised kd-trees.")
      .def_readwrite("checks", &gsvloc::MatchOptions::checks, "FLANN leaves visited per query (accuracy).")
      .def_readwrite("seed", &gsvloc::MatchOptions::seed,
                     "Seeds the forest's randomisation; results are deterministic for a seed.")
      .def_readwrite("num_threads", &gsvloc::MatchOptions::num_threads, "Worker threads; 0 uses OpenMP's default.");

  m.def("extract_features",
        [](const py::object& image_obj, const py::object& options_obj) {
          const auto options = OptionsFrom<gsvloc::SiftOptions>(options_obj, "extract_features", "SiftOptions");
          const auto image = PackedImage(image_obj, "extract_features", "image");
          const auto view = PackedView(image);
          py::gil_scoped_release release;
          return gsvloc::ExtractFeatures(view, options);
        },
        py::arg("image"), py::arg("options") = py::none(), R"doc(
SIFT keypoints and descriptors (OpenCV's SIFT, in C++).

Args:
    image: HxW or HxWxC (C = 1, 3 BGR, 4 BGRA) uint8 image.
    options: gsvloc.SiftOptions, a dict of its fields, or None (defaults).

Returns:
    gsvloc.Features, strongest first; deterministic.
)doc");

  py::class_<gsvloc::MatchIndex>(m, "MatchIndex", R"doc(
A feature set with the FLANN kd-tree forests that matching searches in it.

match_features builds a forest over each side's descriptors on every call.
A MatchIndex keeps them: a set matched many times (a frame against several
panoramas' views, a cached view against many frames) pays for its forest
once, on first use. A forest depends only on MatchOptions' num_trees and
seed, so options that differ in either get a forest each. The matches are bit
for bit those on the bare features. Any number of threads may match against
one index at once. Pickling keeps the features; the forests are rebuilt on
first use.

Args:
    features: gsvloc.Features (copied).
)doc")
      .def(py::init([](const gsvloc::Features& features) { return gsvloc::MatchIndex(features); }),
           py::arg("features"))
      .def("__len__", &gsvloc::MatchIndex::size)
      .def_property_readonly("features", &gsvloc::MatchIndex::features, py::return_value_policy::reference_internal,
                             "The indexed gsvloc.Features (read-only).")
      .def_property_readonly("num_forests", &gsvloc::MatchIndex::num_forests,
                             "How many forests were built so far: one per (num_trees, seed) matched with.")
      .def(py::pickle([](const gsvloc::MatchIndex& index) { return py::bytes(index.features().Serialize()); },
                      [](const py::bytes& data) {
                        return gsvloc::MatchIndex(gsvloc::Features::Deserialize(std::string(data)));
                      }))
      .def("__repr__", [](const gsvloc::MatchIndex& index) {
        return "<gsvloc.MatchIndex of " + std::to_string(index.size()) + " keypoints, " +
               std::to_string(index.num_forests()) + " forests>";
      });

  m.def("match_features",
        [](const py::object& a_obj, const py::object& b_obj, const py::object& options_obj) {
          const auto options = OptionsFrom<gsvloc::MatchOptions>(options_obj, "match_features", "MatchOptions");
          const auto index_of = [](const py::object& obj, const char* name) -> const gsvloc::MatchIndex* {
            if (py::isinstance<gsvloc::MatchIndex>(obj)) return &obj.cast<const gsvloc::MatchIndex&>();
            if (!py::isinstance<gsvloc::Features>(obj)) {
              throw py::type_error(std::string("match_features: ") + name +
                                   " must be gsvloc.Features or gsvloc.MatchIndex (got " +
                                   std::string(py::str(py::type::of(obj).attr("__name__"))) + ")");
            }
            return nullptr;
          };
          const gsvloc::MatchIndex* index_a = index_of(a_obj, "features_a");
          const gsvloc::MatchIndex* index_b = index_of(b_obj, "features_b");
          if (index_a == nullptr && index_b == nullptr) {
            const auto& a = a_obj.cast<const gsvloc::Features&>();
            const auto& b = b_obj.cast<const gsvloc::Features&>();
            py::gil_scoped_release release;
            return gsvloc::MatchFeatures(a, b, options);
          }
          // One bare side: indexed for this call only, the other's forests reused.
          std::optional<gsvloc::MatchIndex> own_a, own_b;
          if (index_a == nullptr) index_a = &own_a.emplace(a_obj.cast<const gsvloc::Features&>());
          if (index_b == nullptr) index_b = &own_b.emplace(b_obj.cast<const gsvloc::Features&>());
          py::gil_scoped_release release;
          return gsvloc::MatchFeatures(*index_a, *index_b, options);
        },
        py::arg("features_a"), py::arg("features_b"), py::arg("options") = py::none(), R"doc(
Nearest-neighbour matching with a FLANN kd-tree forest and Lowe's ratio test.

Args:
    features_a, features_b: gsvloc.Features, or gsvloc.MatchIndex to reuse
        the forests it holds (each side's own choice; the matches are the
        same either way).
    options: gsvloc.MatchOptions, a dict of its fields, or None (defaults:
        ratio 0.8, no cross check).

Returns:
    gsvloc.Matches sorted by index into features_a.
)doc");
}

}  // namespace bindings
}  // namespace gsvloc
