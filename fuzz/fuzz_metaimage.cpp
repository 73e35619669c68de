// MetaImage headers with their data in the file (.mha: raw or zlib-compressed).
#include "fuzz_support.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const sharpct_fuzz::InputFile input("input.mha", data, size);
    sharpct_fuzz::openAndRead(input.path());
    return 0;
}
