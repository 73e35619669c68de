/// @file io/formats.hpp
/// @brief The per-format factories behind openVolume / createVolumeWriter, so each format can
///        live in its own source file (and be tested on its own) while the dispatch stays in
///        one place.
///
/// Callers normally use io::openVolume and io::createVolumeWriter; these are for code that
/// already knows the format (tests, the converters). openVolume's choice, in order: raw
/// options given -> raw (whatever the name); a folder, a glob ('*', '?') or .tif/.tiff -> TIFF
/// stack; otherwise a missing file is IoError "<file>: no such file"; then by extension, case
/// ignored: .h5/.hdf5 (also "file.h5:/dataset"), .nrrd/.nhdr, .mha/.mhd, .vgi, and .raw when a
/// `<stem>.nhdr` lies beside it (what createRawWriter makes); anything else is a FormatError
/// listing the supported formats.
#pragma once

#include "sharpct/grid.hpp"
#include "sharpct/io/reader.hpp"
#include "sharpct/io/writer.hpp"
#include "sharpct/volume.hpp"

#include <memory>
#include <string>

namespace sharpct::io {

/// HDF5 dataset reader; `dataset` empty: the only 3-D dataset of the file.
std::unique_ptr<VolumeReader> openHdf5Volume(const std::string& path, const std::string& dataset);
/// A stack of 2-D TIFF slices: a folder, a glob pattern or one multi-page file. Geometry and
/// isovalue hint from the first slice's ImageDescription (ImageJ's keys, or the exact ones
/// createTiffWriter adds) or its resolution tags; see src/io/tiff_stack.cpp.
std::unique_ptr<VolumeReader> openTiffStack(const std::string& folderOrGlob);
std::unique_ptr<VolumeWriter> createHdf5Writer(const std::string& path, const VolumeInfo& info);
std::unique_ptr<VolumeWriter> createTiffWriter(const std::string& path, const VolumeInfo& info);

/// NRRD (attached or detached header; raw or gzip encoding), parsed by io::readNrrdHeader.
/// Scalar volumes only (a 4-D vector volume is a FormatError: use io::readNrrd). Raw data are
/// read with pread, any box, and their size is checked here; gzip data are inflated forward
/// (see detail/file_readers.hpp: at most kMaxBackPlanes planes back, an early end of the
/// stream reported when reached, naming the plane). format: "nrrd" or "nrrd-gzip".
std::unique_ptr<VolumeReader> openNrrdVolume(const std::string& path);
/// A headerless raw file described by `raw` (which must be given()): the file must hold
/// exactly offsetBytes + nx*ny*nz samples (FormatError "truncated: needs N bytes, file has M",
/// or "file has M bytes, raw options ... describe N"). format: "raw".
std::unique_ptr<VolumeReader> openRawVolume(const std::string& path, const RawOptions& raw);
/// A Volume Graphics .vgi header and the raw .vol file it names (layout and accepted keys: see
/// src/io/raw_reader.cpp). Contradictory sizes or types are a FormatError naming the keys and
/// lines; a missing .vol an IoError naming it and the .vgi. format: "vgi".
std::unique_ptr<VolumeReader> openVgiVolume(const std::string& path);
/// MetaImage: .mha (ElementDataFile = LOCAL) or .mhd (one separate data file); raw or zlib
/// (CompressedData = True, inflated forward like NRRD gzip). Keys: see src/io/metaimage.cpp;
/// `Isovalue = v` is the isovalue hint, unknown keys go to keyValues. format: "mha".
std::unique_ptr<VolumeReader> openMetaImage(const std::string& path);

/// NRRD0004 with attached header, the header of io::writeNrrd (space directions, space origin,
/// key/values, `isovalue:=`); `gzip` selects gzip encoding, deflated slab by slab (level 6).
std::unique_ptr<VolumeWriter> createNrrdWriter(const std::string& path, const VolumeInfo& info,
                                               bool gzip);
/// The raw little-endian samples at `path`, plus a detached NRRD header `<stem>.nhdr` beside
/// them (written by close(), naming the data file by its file name), so the output describes
/// itself: open it as `<stem>.nhdr`, or as `<stem>.raw` (openVolume finds the .nhdr).
std::unique_ptr<VolumeWriter> createRawWriter(const std::string& path, const VolumeInfo& info);
/// MetaImage, little-endian, uncompressed: `.mha` (header then data, ElementDataFile = LOCAL)
/// or `.mhd` (header written by close(), data in `<stem>.raw`); geometry as ElementSpacing,
/// Offset, TransformMatrix (the directions) and AnatomicalOrientation (their ITK code). The
/// isovalue hint goes in as
/// `Isovalue = v`; keyValues that MetaImage can hold (one-word keys that are not MetaIO's own,
/// one-line values) as `key = value`, others are dropped with a warning. Other extensions:
/// ValueError.
std::unique_ptr<VolumeWriter> createMetaImageWriter(const std::string& path,
                                                    const VolumeInfo& info);

/// Throws FormatError naming `source` and the voxel (global i,j,k) if float/double data holds
/// NaN/Inf. `data` holds box.count() samples of `type`, x fastest; integer types pass at once.
void checkFiniteSamples(const Box& box, const void* data, ScalarType type,
                        const std::string& source);

}  // namespace sharpct::io
