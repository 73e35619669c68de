// VGStudio .vgi headers; the raw file they name is the input itself or a fixed one beside it.
#include "fuzz_support.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    static const std::string rawBeside = [] {
        const std::vector<std::uint8_t> bytes(4096, 7);
        return sharpct_fuzz::writeFixedFile("volume.raw", bytes.data(), bytes.size());
    }();
    (void)rawBeside;
    const sharpct_fuzz::InputFile input("input.vgi", data, size);
    sharpct_fuzz::openAndRead(input.path());
    return 0;
}
