/// @file io/ply.hpp
/// @brief Isosurface vertices as a binary little-endian PLY point set, written in one
///        streaming pass, and a reader for tests.
///
/// The file holds one element `vertex` and nothing else; its header is exactly
/// @code
///     ply
///     format binary_little_endian 1.0
///     comment <one line per line of the writer's comment; none if it is empty>
///     element vertex 0000000042
///     property float x
///     property float y
///     property float z
///     property uchar type
///     property float dx
///     property float dy
///     property float dz
///     property int cube_i
///     property int cube_j
///     property int cube_k
///     property uchar gradients
///     end_header
/// @endcode
/// followed by 38 bytes per vertex in that order, no padding: x, y, z the world position in
/// millimetres; type 1 smooth, 2 edge, 3 corner (VertexType); dx, dy, dz the unit edge
/// direction (0 for smooth and corner vertices); cube_i/j/k the active cube that produced the
/// vertex; gradients the number of selected gradients (IsoVertex::selectedCount).
/// IsoVertex::fallback is not stored.
///
/// The vertex count is not known until the end of a streaming run, so the header carries it
/// in a fixed-width field of kPlyCountDigits decimal digits with leading zeros, patched in
/// place by close(). Leading zeros are plain decimal to every PLY reader checked (VTK's
/// vtkPLYReader, Python int(), rply's atoi, tinyply's stream >>); the one way to misread them
/// would be a parser calling strtol with base 0 (octal), and the tests use a count with a 9
/// in it so that such a reader would fail visibly rather than silently. Same vertices and
/// comment give the same bytes: the header holds no time stamp or version string.
#pragma once

#include "sharpct/vertex.hpp"

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

namespace sharpct::io {

/// Width of the zero-padded vertex count in the header: up to 9 999 999 999 vertices, beyond
/// what readers holding the count in a 32-bit int accept anyway.
constexpr int kPlyCountDigits = 10;
/// Bytes per vertex record in the body.
constexpr std::size_t kPlyVertexBytes = 38;

/// Streams IsoVertex records to a PLY file. Writes are buffered (about 1 MiB), so write() of
/// one vertex is a few stores, not a system call. Not thread-safe: feed it from one serial
/// node. Movable, not copyable.
class PlyPointWriter {
public:
    /// Creates (truncates) the file at path and writes the header. comment is stored as
    /// `comment` lines (split at newlines; none for an empty comment). Throws IoError if the
    /// file cannot be created.
    PlyPointWriter(const std::filesystem::path& path, const std::string& comment);
    /// Finishes the file as close() would if close() was not called, swallowing errors: a
    /// writer destroyed by an exception still leaves a self-consistent file (the OutputSet
    /// around it normally removes it anyway).
    ~PlyPointWriter();

    PlyPointWriter(PlyPointWriter&& other) noexcept;
    PlyPointWriter& operator=(PlyPointWriter&& other) noexcept;
    PlyPointWriter(const PlyPointWriter&) = delete;
    PlyPointWriter& operator=(const PlyPointWriter&) = delete;

    /// Appends one vertex. Throws ValueError if a cube index does not fit the int property,
    /// IoError on a write failure, std::logic_error after close().
    void write(const IsoVertex& v);
    /// Appends n vertices starting at first.
    void write(const IsoVertex* first, std::size_t n);
    /// Appends every vertex record of `ply`, a file this writer's class wrote (any comment),
    /// byte for byte: a merge of shards' vertex files is the file one run writes. Throws
    /// FormatError (naming `ply`) if its header is not the writer's or its body is not whole
    /// records of its count, IoError if it cannot be read.
    void appendRecordsOf(const std::filesystem::path& ply);
    /// Flushes, patches the vertex count into the header and closes the file. Throws IoError
    /// on failure (naming the file) and if more than 10^kPlyCountDigits - 1 vertices were
    /// written. A second call does nothing.
    void close();

    /// Vertices written so far.
    std::uint64_t count() const { return mCount; }
    const std::filesystem::path& path() const { return mPath; }

private:
    void flushBuffer();
    void finish();

    std::filesystem::path mPath;
    std::FILE* mFile = nullptr;
    std::vector<unsigned char> mBuffer;
    std::size_t mFill = 0;        ///< bytes of mBuffer in use
    long mCountOffset = 0;        ///< byte offset of the count digits in the header
    std::uint64_t mCount = 0;
};

/// Reads a PLY file written by PlyPointWriter (or any binary little-endian PLY whose vertex
/// element has those properties, in any order and with any other elements/properties
/// around them). Position is converted back to double, so it equals the written float.
/// Throws IoError if the file cannot be opened and FormatError (naming the file) for a file
/// that is not binary little-endian PLY, lacks a required property or is truncated.
std::vector<IsoVertex> readPly(const std::filesystem::path& path);

}  // namespace sharpct::io
