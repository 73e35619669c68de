// The brick-level NRRD reader: the header is parsed and validated by io::readNrrdHeader (the
// same code as the in-memory reader), the samples are read by the shared layouts of
// detail/file_readers.hpp: pread at the data offset for raw encoding, a forward-only stream
// with a ring of back planes for gzip.
#include "sharpct/detail/file_readers.hpp"
#include "sharpct/detail/nrrd_internal.hpp"
#include "sharpct/error.hpp"
#include "sharpct/io/formats.hpp"
#include "sharpct/io/nrrd.hpp"

#include <fstream>

namespace fs = std::filesystem;

namespace sharpct::io {

std::unique_ptr<VolumeReader> openNrrdVolume(const std::string& path) {
    detail::requireFile(path);
    const NrrdHeader h = readNrrdHeader(path);
    if (h.components != 1)
        throw FormatError(path + ": a vector volume (dimension 4, sizes '3 nx ny nz'); the "
                                 "brick reader reads scalar volumes (dimension 3) only");
    if (h.detached) detail::requireFile(h.dataPath, "data file named by " + path);

    VolumeInfo info;
    info.geometry = h.geometry;
    info.type = h.type;
    info.sourcePath = path;
    info.format = h.encoding == NrrdEncoding::Gzip ? "nrrd-gzip" : "nrrd";
    info.isovalueHint = h.isovalue;
    info.keyValues = h.keyValues;
    const bool bigEndian = h.endian.value_or(NrrdEndian::Little) == NrrdEndian::Big;

    // Line skip counts lines of the data file from the data offset, compressed or not.
    std::uint64_t pos = h.dataOffset;
    if (h.lineSkip > 0) {
        std::ifstream in(h.dataPath, std::ios::binary);
        if (!in) throw IoError(h.dataPath.string() + ": cannot open");
        in.seekg(static_cast<std::streamoff>(h.dataOffset));
        pos += detail::nrrdSkipLines(h.dataPath, in, h.lineSkip);
    }
    if (h.encoding == NrrdEncoding::Raw) {
        const std::uint64_t start = detail::nrrdRawDataStart(h, pos);
        return detail::makeRawFileReader(std::move(info), h.dataPath, start, bigEndian);
    }
    // For compressed data, byte skip counts decompressed bytes (as in teem).
    return detail::makeInflatingReader(std::move(info), h.dataPath, pos,
                                       static_cast<std::uint64_t>(h.byteSkip),
                                       detail::ZFormat::Gzip, bigEndian);
}

}  // namespace sharpct::io
