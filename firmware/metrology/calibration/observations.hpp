// One mirror pose's correspondences: camera pixel -> decoded absolute screen
// coordinate (u, v), the input of the screen calibration (section 3, step 2).
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "metrology/core/grid.hpp"
#include "base/status.hpp"
#include "metrology/fringe/decode.hpp"

namespace pmd {

struct PoseObservations {
  std::string name;                    // the pose as the user named it (dataset path); used in errors
  std::vector<Eigen::Vector2d> pixel;  // camera pixel centre (x, y)
  std::vector<Eigen::Vector2d> uv;     // decoded screen coordinate, screen px

  std::size_t size() const { return pixel.size(); }
};

struct ObservationOptions {
  // Every stride-th camera pixel along x and y (1 = every valid pixel, as the
  // paper). Neighbouring pixels' decodes are correlated through the lens
  // blur, so 2..4 loses little information and saves time.
  int stride_px = 4;
  // Fewer valid correspondences than this is an error naming the pose.
  std::size_t min_observations = 200;
  // Pixels within this many pixels of an invalid one are left out, on top
  // of the decoder's own erosion: at the mirror's rim and the panel's edge
  // the lens blur mixes in the dark surroundings and biases the phase.
  int edge_margin_px = 2;
};

// The valid pixels of a decode (reject == 0, u and v finite and on the
// panel, 0..W-1 and 0..H-1 plus half a pixel). Errors (naming `name`):
// a NaN-only or nearly empty decode, a stride < 1.
Expected<PoseObservations> observations_from_decode(const DecodeResult& decoded, const std::string& name,
                                                    int screen_width_px, int screen_height_px,
                                                    const ObservationOptions& options = {});

// The same from u, v images (NaN = no data), e.g. a simulator's truth maps.
Expected<PoseObservations> observations_from_maps(const Image<float>& u, const Image<float>& v,
                                                  const std::string& name, int screen_width_px,
                                                  int screen_height_px, const ObservationOptions& options = {});

}  // namespace pmd
