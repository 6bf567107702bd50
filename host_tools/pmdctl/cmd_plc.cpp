#include <memory>

#include "pmdctl/common.hpp"
#include "pmdctl/plc_view.hpp"

namespace pmdctl {

void add_plc_command(CLI::App& app, const Globals& g, int* code) {
  auto pa = std::make_shared<PlcViewArgs>();
  auto* plcv = app.add_subcommand("plc", "the PLC's live registers, read over Modbus TCP as a PLC reads them (writes nothing)");
  plcv->add_option("--plc", pa->address, "pmdd's PLC server, HOST:PORT (default 127.0.0.1:1502)");
  plcv->add_option("--unit", pa->unit_id, "Modbus unit id (default 1)")->check(CLI::Range(0, 255));
  plcv->add_option("--word-order", pa->word_order, "float word order, ABCD or CDAB (as pmdd's plc.word_order)");
  plcv->add_flag("--watch", pa->watch, "refresh twice a second until Ctrl-C");
  plcv->add_option("--count", pa->count, "with --watch: stop after this many reads");
  plcv->callback([&g, code, pa] {
    pa->json = g.json;
    *code = plc_view(*pa);
  });
}

}  // namespace pmdctl
