// One TIFF slice as a stack: libtiff's parsing, then sharpct's checks of the directory.
#include "fuzz_support.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const sharpct_fuzz::InputFile input("input.tif", data, size);
    sharpct_fuzz::openAndRead(input.path());
    return 0;
}
