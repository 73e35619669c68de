/// @file io/nrrd.hpp
/// @brief Reading and writing NRRD volumes (attached `.nrrd` and detached `.nhdr` headers),
///        the format of the sharpiso test data and a common exchange format for CT volumes.
///
/// What is supported, following the NRRD specification (teem.sourceforge.net/nrrd/format.html):
/// - magics NRRD0001 ... NRRD0005 (and the early "NRRD00.01");
/// - encodings `raw` and `gzip`/`gz`; `ascii`/`text`/`txt`, `hex` and `bzip2`/`bz2` are
///   rejected with a FormatError;
/// - the sample types that map onto ScalarType (8/16/32-bit integers, float, double) under every
///   name the specification allows ("uchar", "unsigned char", "uint8", "uint8_t", ...); 64-bit
///   integers and "block" are rejected;
/// - dimension 3 (a scalar volume) or dimension 4 with a first axis of size 3 (a vector volume,
///   vector component fastest: the `*.grad.nrrd` layout). Nothing else;
/// - geometry from `spacings:` or `space directions:` (a full 3x3 matrix: flips, rotations)
///   + `space origin:` (or `axis mins:`), in `space units:` / `units:` (mm when absent);
/// - `line skip:` and `byte skip:` (including -1, "data at the end of the file", raw only);
/// - detached headers with `data file:` (or `datafile:`), relative to the header's folder.
///   Multi-file data (`data file: LIST`, or a printf pattern with min/max/step) is rejected.
///
/// Every error names the file. Missing or unreadable files throw IoError; anything wrong with
/// the contents throws FormatError and says what was expected versus found.
#pragma once

#include "sharpct/grid.hpp"
#include "sharpct/volume.hpp"

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace sharpct::io {

enum class NrrdEncoding { Raw, Gzip };
enum class NrrdEndian { Little, Big };

/// Options for readNrrdHeader / readNrrd.
struct NrrdReadOptions {
    /// Where warnings go (missing spacing, orientation dropped, ...), one human-readable
    /// message each, already naming the file and without a "warning:" prefix. Empty (the
    /// default): print "warning: <message>" to stderr.
    std::function<void(const std::string&)> warn;
    /// Reject float/double data holding NaN or Inf (FormatError naming the first bad voxel).
    /// Default on: every kernel downstream assumes finite samples. Costs one pass over the data.
    bool rejectNonFinite = true;
};

/// A parsed NRRD header: the raw fields as written plus the volume geometry derived from them.
struct NrrdHeader {
    std::filesystem::path headerPath;   ///< the file that was opened
    std::filesystem::path dataPath;     ///< file holding the data (== headerPath if attached)
    bool detached = false;              ///< true if the header names a `data file:`
    std::string magic;                  ///< first line, e.g. "NRRD0004"

    ScalarType type = ScalarType::Float32;
    std::string typeName;               ///< the type as spelled in the file
    int dimension = 0;
    std::vector<Index> sizes;           ///< one per axis, axis 0 fastest
    /// `spacings:` per axis, NaN where the file says "nan"; empty if the field is absent.
    std::vector<double> spacings;
    int spaceDimension = 0;             ///< from `space dimension:` or `space:`; 0 if absent
    /// `space directions:` per axis (spaceDimension entries each, empty for "none"); empty if
    /// the field is absent.
    std::vector<std::vector<double>> spaceDirections;
    std::vector<double> spaceOrigin;    ///< `space origin:`; empty if absent
    /// `space units:` per world axis ("mm", "um", ...); empty if absent (millimetres).
    std::vector<std::string> spaceUnits;
    /// `units:` per axis, the unit of `spacings:` and `axis mins:`; empty if absent.
    std::vector<std::string> units;
    std::vector<double> axisMins;       ///< `axis mins:` (NaN for "nan"); empty if absent
    std::vector<std::string> centers;   ///< `centers:` ("cell", "node", "???"); may be empty
    std::vector<std::string> kinds;     ///< `kinds:`; may be empty
    std::optional<NrrdEndian> endian;   ///< absent is allowed only for 1-byte types
    NrrdEncoding encoding = NrrdEncoding::Raw;
    std::string encodingName;           ///< the encoding as spelled in the file
    std::int64_t lineSkip = 0;          ///< lines of the data file to skip before the data
    /// Bytes to skip after the line skip (of the decompressed stream for gzip); -1 (raw only):
    /// the data are the last dataBytes() bytes of the data file.
    std::int64_t byteSkip = 0;
    /// Byte offset in dataPath where skipping starts: the header's length (including the blank
    /// line that ends it) for attached headers, 0 for detached ones.
    std::uint64_t dataOffset = 0;

    /// Every `field: description` line, under its name as written ("space directions").
    std::map<std::string, std::string> fields;
    /// Every `key:=value` line, unescaped ("\n" and "\\").
    std::map<std::string, std::string> keyValues;
    /// The key "isovalue" as a number (a FormatError if it is not a finite number).
    std::optional<double> isovalue;

    /// Derived: 1 for dimension 3, 3 for the 4-D vector layout.
    int components = 1;
    /// Derived, in millimetres (`space units:` / `units:` converted: mm, um/µm/micron, nm,
    /// cm, m, in; an unknown unit is a FormatError, an empty one mm with a warning): dims from
    /// the spatial axes; spacing from `spacings:` or the lengths of `space directions:` (1
    /// with a warning where neither gives a finite value); directions the unit `space
    /// directions:` of a 3-D space (a rotation, possibly flipped: anything else is a
    /// FormatError; identity when absent or some axis is 'none'); origin from `space origin:`,
    /// else `axis mins:` (shifted by half a spacing for cell-centred axes), else 0. World
    /// coordinates are the header's own space (RAS, LPS, scanner-xyz: not converted).
    GridGeometry geometry;

    /// Bytes of decoded sample data the header announces (sizes x sample size).
    std::uint64_t dataBytes() const;
};

/// Parse and validate the header of `path` (attached or detached) without reading the data.
/// Throws IoError if the file cannot be opened or read, FormatError if it is not a NRRD file
/// the reader supports (see the file comment). Warnings go to options.warn. Cost: reads only
/// the header.
NrrdHeader readNrrdHeader(const std::filesystem::path& path, const NrrdReadOptions& options = {});

/// Read a NRRD volume in its native sample type (no conversion, no float copy; big-endian data
/// are byte-swapped in place, gzip is inflated straight into the volume buffer).
///
/// The result has components() 1 (dimension 3) or 3 (dimension 4, sizes "3 nx ny nz"),
/// `keyValues` from the header's `key:=value` lines, `isovalueHint` from the key "isovalue" and
/// `sourcePath` set to `path`. For raw data with byte skip >= 0 the data section must be
/// exactly the announced size (a longer file means the header lies about the sizes); a gzip
/// stream must decompress to exactly that size and pass its CRC check (bytes after the end of
/// the gzip stream are ignored, as teem does; concatenated gzip members are one stream).
///
/// Throws IoError (missing or unreadable file) or FormatError (bad contents, truncated or
/// over-long data, corrupt gzip, NaN/Inf samples when options.rejectNonFinite). Cost: one
/// read of the file plus one pass for the byte swap and one for the NaN check where they apply.
Volume readNrrd(const std::filesystem::path& path, const NrrdReadOptions& options = {});

/// Options for writeNrrd.
struct NrrdWriteOptions {
    NrrdEncoding encoding = NrrdEncoding::Raw;
    /// zlib level 1 (fast) ... 9 (small) for gzip; default 6, zlib's own default.
    int gzipLevel = 6;
};

/// Write `volume` to `path` as an attached-header NRRD0004 file, little-endian.
///
/// Scalar volumes are written with dimension 3; components == 3 with dimension 4, sizes
/// "3 nx ny nz", kinds "vector domain domain domain". Geometry goes into `space dimension: 3`,
/// `space directions:` (the unit directions times the spacing), `space units:` mm and
/// `space origin:` (values printed with %.17g, so they
/// read back exactly); `keyValues` as `key:=value` lines and `isovalueHint` as
/// `isovalue:=<%.17g>` (replacing any "isovalue" entry of keyValues). The file is written at
/// `path` directly; callers that need atomic replacement write to a temporary name and rename.
///
/// Throws ValueError for a volume that cannot be written (empty, components not 1 or 3,
/// non-finite or non-positive spacing, non-finite origin or isovalue, a key that is empty,
/// starts with '#' or holds ":=", a key or value holding '\r'; newlines and backslashes are
/// escaped as the format asks), IoError if the file cannot be created or written.
void writeNrrd(const std::filesystem::path& path, const Volume& volume,
               const NrrdWriteOptions& options = {});

}  // namespace sharpct::io
