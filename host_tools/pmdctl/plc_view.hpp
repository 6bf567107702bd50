// `pmdctl plc`: the PLC's registers as pmdd serves them (Modbus TCP, as a
// PLC reads them), decoded by docs/plc-register-map.md. A read-only
// client: it writes nothing, so it may watch a tool a PLC is driving.
#pragma once

#include <string>

namespace pmdctl {

struct PlcViewArgs {
  std::string address = "127.0.0.1:1502";  // pmdd's PLC server, host:port
  int unit_id = 1;
  std::string word_order = "ABCD";  // as pmdd's plc.word_order
  bool watch = false;               // refresh twice a second until Ctrl-C (or count)
  int count = 0;
  bool json = false;
};

// Exit codes as pmdctl's: 0, 2 usage, 3 cannot connect or no answer.
int plc_view(const PlcViewArgs& args);

}  // namespace pmdctl
