#include "pmd/protocol/api.hpp"

#include "pmd/v1/tool.pb.h"

namespace pmd::protocol {

void default_limits(v1::Limits& limits) {
  limits.set_max_message_bytes(kMaxMessageBytes);
  limits.set_max_chunk_bytes(kMaxChunkBytes);
  limits.set_default_chunk_bytes(kDefaultChunkBytes);
  limits.set_max_page_size(kMaxPageSize);
  limits.set_default_page_size(kDefaultPageSize);
  limits.set_max_recipe_bytes(kMaxRecipeBytes);
  limits.set_max_config_bytes(kMaxConfigBytes);
  limits.set_max_calibration_bytes(kMaxCalibrationBytes);
  limits.set_max_wafer_id_length(kMaxWaferIdLength);
  limits.set_max_lot_length(kMaxLotLength);
  limits.set_max_slot(kMaxSlot);
  limits.set_event_queue_capacity(kEventQueueCapacity);
}

}  // namespace pmd::protocol
