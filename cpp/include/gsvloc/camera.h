// Pinhole camera model shared by every stage.
//
// Convention: OpenCV pinhole. Camera frame x right, y down, z forward. Pixel
// centres sit at integer coordinates; pixel (x, y) has the ray
// ((x - cx) / fx, (y - cy) / fy, 1). No distortion.
#ifndef GSVLOC_CAMERA_H_
#define GSVLOC_CAMERA_H_

#include <string>

namespace gsvloc {

// Largest image side, pixels, that any camera may have.
constexpr int kMaxSidePx = 1 << 16;

struct Camera {
  double fx = 0.0;  // Focal length along x, pixels. Must be > 0.
  double fy = 0.0;  // Focal length along y, pixels. Must be > 0.
  double cx = 0.0;  // Principal point x, pixels (OpenCV coordinates).
  double cy = 0.0;  // Principal point y, pixels (OpenCV coordinates).
  int width = 0;    // Image width, pixels. Must be > 0.
  int height = 0;   // Image height, pixels. Must be > 0.

  // Square pixels, principal point at the image centre ((width - 1) / 2,
  // (height - 1) / 2) and fx = fy = (width / 2) / tan(hfov_deg / 2).
  // Throws std::invalid_argument unless 0 < hfov_deg < 180 and both sizes are
  // positive.
  static Camera FromFov(double hfov_deg, int width, int height);

  // Horizontal and vertical field of view between the outer pixel edges, deg.
  double HfovDeg() const;
  double VfovDeg() const;

  // True when every field is finite, the focal lengths are in [1e-6, 1e12],
  // |cx| and |cy| are at most 1e9 and both sizes are in [1, kMaxSidePx]. Otherwise writes the first violated rule to *error
  // (when error is not null) and returns false.
  bool Check(std::string* error) const;
};

}  // namespace gsvloc

#endif  // GSVLOC_CAMERA_H_
