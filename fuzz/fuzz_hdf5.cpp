// HDF5 files: open (dataset choice, type, shape, filters, storage, attributes) and a read.
#include "fuzz_support.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const sharpct_fuzz::InputFile input("input.h5", data, size);
    sharpct_fuzz::openAndRead(input.path());
    return 0;
}
