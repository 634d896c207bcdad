// lgtsim view, in a build without Boost (app/CMakeLists.txt): the command
// exists and says what it needs.
#include <memory>

#include "app/commands.h"
#include "core/error.h"

namespace lgtsim::cli {

void AddViewCommand(CLI::App& app) {
  CLI::App* sub = app.add_subcommand("view", "Serve an interactive viewer (not built: needs Boost.Beast)");
  sub->allow_extras();
  sub->callback([] {
    throw Error(
        "view: this lgtsim was built without Boost.Beast; install libboost-dev (1.74 or later) and rebuild");
  });
}

}  // namespace lgtsim::cli
