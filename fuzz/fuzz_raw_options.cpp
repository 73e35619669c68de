// Headerless raw input: the first line holds the options as a user types them
// ("X,Y,Z TYPE OFFSET ENDIAN SPACING"), the rest of the input is the file.
#include "fuzz_support.hpp"

#include "../src/cli/options.hpp"

#include <cstdlib>
#include <sstream>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::string input(reinterpret_cast<const char*>(data), size);
    const std::size_t eol = input.find('\n');
    if (eol == std::string::npos) return 0;
    std::istringstream line(input.substr(0, eol));
    std::string dims, type, offset, endian, spacing;
    line >> dims >> type >> offset >> endian >> spacing;
    sharpct::io::RawOptions raw;
    try {
        raw.dims = sharpct::cli::parseIndexTriple(dims, "--raw-dims");
        raw.type = sharpct::scalarTypeFromName(type);
        raw.offsetBytes = std::strtoull(offset.c_str(), nullptr, 10) % 4096;
        raw.bigEndian = endian == "big";
        if (!spacing.empty()) raw.spacingMm = sharpct::cli::parseTriple(spacing, "--raw-spacing");
    } catch (const sharpct::Error&) {
        return 0;
    }
    const std::string body = input.substr(eol + 1);
    const sharpct_fuzz::InputFile file("input.raw", reinterpret_cast<const std::uint8_t*>(body.data()), body.size());
    sharpct_fuzz::openAndRead(file.path(), raw);
    return 0;
}
