// HDF5 files: open (dataset choice, type, shape, filters, storage, attributes) and a read.
#include "fuzz_support.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    sharpct_fuzz::openAndRead(sharpct_fuzz::writeFile("input.h5", data, size));
    return 0;
}
