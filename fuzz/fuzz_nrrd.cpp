// NRRD headers, attached data (raw and gzip): the streaming reader and the whole-volume one.
#include "fuzz_support.hpp"

#include "sharpct/io/nrrd.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const sharpct_fuzz::InputFile input("input.nrrd", data, size);
    const std::string& path = input.path();
    sharpct_fuzz::openAndRead(path);
    try {
        const sharpct::io::NrrdHeader h = sharpct::io::readNrrdHeader(path);
        if (h.dataBytes() <= (4u << 20)) (void)sharpct::io::readNrrd(path);
    } catch (const sharpct::Error&) {
    }
    return 0;
}
