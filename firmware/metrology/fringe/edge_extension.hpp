// Edge extension of the decoded coordinates (docs/decisions.md "Edge
// extension").
//
// The lens blur mixes the dark beyond a boundary (the wafer's rim, a
// scattering die) into the first rings of pixels inside it, which biases
// their phase, so the decoder erodes its mask (DecodeOptions::erode_px).
// That costs a node band of about erode_px pixels at every boundary. The
// coordinate itself is smooth on the scale of a few pixels (it is the
// panel seen through a mirror that bends over metres), so the eroded
// pixels that still look at the wafer get a coordinate from a local
// least-squares quadratic of the kept pixels around them: no dark is mixed
// into it. One fit serves a tile of 4 x 4 pixels (its support: the tile
// grown by rings + support_px), so the cost follows the boundary's length,
// not the image's size. The value's sigma is the fit's noise gain times
// the support's mean sigma.
#pragma once

#include <cstddef>

#include "metrology/fringe/decode.hpp"

namespace pmd {

struct EdgeExtensionOptions {
  // Eroded pixels within this Chebyshev distance of a kept pixel are
  // candidates (at most erode_px - 1: the outermost eroded ring is where
  // the blur carried fringes onto the dark, DecodeOptions::erode_px).
  int rings = 2;
  // A candidate must still see the wafer: its modulation at least this
  // fraction of its support's mean. A pixel whose centre lies on a
  // straight boundary sees half of it through a symmetric blur. 0.5 let
  // pixels just off the rim through (24 of 15 872 on the patterned wafer
  // at 0.5 mm/px), 0.6 three at die corners on another rig (blur 1.0 px);
  // 0.7 none, and keeps 97 % of the innermost ring's on-mirror pixels
  // (test_accuracy_edge).
  double min_modulation_ratio = 0.7;
  // How far the fit's support reaches beyond its tile, beyond the ring
  // distance: the tile grown by rings + support_px on each side.
  int support_px = 4;
  // At least this many kept pixels in the window (for the quadratic; for
  // the plane that replaces it in a sliver of data too narrow for one),
  // and the fit's value no noisier than this many times one pixel of its
  // support (an extrapolation past a corner of the data is refused; two
  // rings out from a straight boundary a 13 x 13 window's quadratic has
  // gain 1.11, a tile's larger window less).
  int min_support = 20;
  int min_support_plane = 8;
  double max_noise_gain = 1.5;
};

// Replaces, in place, the coordinates of the eroded pixels (reject ==
// kRejectEroded) that qualify by the fit's value and sigma, and marks them
// valid (reject = 0). Every fit reads only pixels that were valid on entry,
// so the result does not depend on the order of the pixels. Returns the
// number of pixels extended; d.stats.extended and .valid count them.
std::size_t extend_to_edges(DecodeResult& d, const EdgeExtensionOptions& options = {});

}  // namespace pmd
