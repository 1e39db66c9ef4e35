// The image type every stage reads: a non-owning, strided view of pixels
// that the bindings build over NumPy arrays without copying.
#ifndef GSVLOC_IMAGE_H_
#define GSVLOC_IMAGE_H_

#include <cstddef>

namespace gsvloc {

// A non-owning, strided view of an HxWxC image. Strides are in elements and
// may be negative.
template <typename T>
struct ImageView {
  const T* data = nullptr;
  int height = 0;
  int width = 0;
  int channels = 1;
  std::ptrdiff_t row_stride = 0;      // Elements between rows.
  std::ptrdiff_t col_stride = 0;      // Elements between columns.
  std::ptrdiff_t channel_stride = 1;  // Elements between channels.

  // A densely packed, row-major HxWxC view.
  static ImageView Packed(const T* data, int height, int width, int channels) {
    ImageView view;
    view.data = data;
    view.height = height;
    view.width = width;
    view.channels = channels;
    view.row_stride = static_cast<std::ptrdiff_t>(width) * channels;
    view.col_stride = channels;
    view.channel_stride = 1;
    return view;
  }
};

}  // namespace gsvloc

#endif  // GSVLOC_IMAGE_H_
