// "aravis": GigE Vision and USB3 Vision cameras through Aravis 0.8. The
// camera is opened by device id, serial number, user-defined name
// (DeviceUserID) or address; on GigE the packet size is negotiated and
// missing packets are resent; a frame whose buffer status is not success is
// reported with its status, never passed on; losing the device's control
// channel is kDeviceLost. No Aravis header leaves this folder.
#pragma once

#include "hal/registry.hpp"

namespace pmd::hal::aravis {

void add_backends(Backends& backends);

}  // namespace pmd::hal::aravis
