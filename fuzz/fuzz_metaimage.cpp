// MetaImage headers with their data in the file (.mha: raw or zlib-compressed).
#include "fuzz_support.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    sharpct_fuzz::openAndRead(sharpct_fuzz::writeFile("input.mha", data, size));
    return 0;
}
