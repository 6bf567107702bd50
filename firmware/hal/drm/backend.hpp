// "drm": the pattern display through DRM/KMS (libdrm): a connector and mode
// from the config (or the panel's preferred mode), two dumb buffers flipped
// with page-flip events, so show() returns the vblank time at which the
// pattern went on the panel. The CRTC found at open is put back on close
// (pmdd closes the devices on SIGTERM too). Opening a card that another
// process holds DRM master on is kBusy, with that said.
#pragma once

#include "hal/registry.hpp"

namespace pmd::hal::drm {

void add_backends(Backends& backends);

}  // namespace pmd::hal::drm
