// A borrowed image: rows of samples that live elsewhere (an Image, or a
// camera's buffer that the pipeline reads in place). Row y starts at
// data + y * stride; stride counts samples and is at least width, so a
// camera row with padding reads as it is.
#pragma once

#include <cstddef>

#include "metrology/core/grid.hpp"

namespace pmd {

template <class T>
struct ImageView {
  const T* data = nullptr;
  int width = 0, height = 0;
  std::size_t stride = 0;  // samples from one row to the next

  const T* row(int y) const { return data + static_cast<std::size_t>(y) * stride; }
  const T& operator()(int x, int y) const { return row(y)[x]; }
  bool empty() const { return data == nullptr || width <= 0 || height <= 0; }
};

template <class T>
ImageView<T> view(const Image<T>& image) {
  return {image.data.data(), image.width, image.height, static_cast<std::size_t>(image.width)};
}

}  // namespace pmd
