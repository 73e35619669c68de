#include "sharpct/version.hpp"

namespace sharpct {

const char* version() { return SHARPCT_VERSION; }

}  // namespace sharpct
