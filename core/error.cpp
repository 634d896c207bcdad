#include "core/error.h"

namespace lgtsim {

void Require(bool condition, const std::string& message) {
  if (!condition) throw Error(message);
}

}  // namespace lgtsim
