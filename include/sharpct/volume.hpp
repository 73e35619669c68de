/// @file volume.hpp
/// @brief A scalar (or small-vector) volume held in memory in its native sample type.
///
/// Samples stay in the type they were stored in (uint8 ... double); kernels are templated on
/// that type and dispatched once (see visitScalarType), so no float copy of a volume is made.
#pragma once

#include "sharpct/detail/page_buffer.hpp"

#include "sharpct/error.hpp"
#include "sharpct/grid.hpp"

#include <cstddef>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <type_traits>
#include <vector>

namespace sharpct {

enum class ScalarType { UInt8, Int8, UInt16, Int16, UInt32, Int32, Float32, Float64 };

std::size_t scalarSize(ScalarType t);
/// Name as used in summaries and on the command line: "uint8", ..., "float", "double".
const char* scalarTypeName(ScalarType t);
/// Inverse of scalarTypeName; throws ValueError on an unknown name.
ScalarType scalarTypeFromName(const std::string& name);

template <class T>
constexpr ScalarType scalarTypeOf() {
    if constexpr (std::is_same_v<T, std::uint8_t>) return ScalarType::UInt8;
    else if constexpr (std::is_same_v<T, std::int8_t>) return ScalarType::Int8;
    else if constexpr (std::is_same_v<T, std::uint16_t>) return ScalarType::UInt16;
    else if constexpr (std::is_same_v<T, std::int16_t>) return ScalarType::Int16;
    else if constexpr (std::is_same_v<T, std::uint32_t>) return ScalarType::UInt32;
    else if constexpr (std::is_same_v<T, std::int32_t>) return ScalarType::Int32;
    else if constexpr (std::is_same_v<T, float>) return ScalarType::Float32;
    else {
        static_assert(std::is_same_v<T, double>, "unsupported sample type");
        return ScalarType::Float64;
    }
}

/// Call f(T{}) with T the C++ type of t: the single place that turns a runtime sample type
/// into a template argument.
template <class F>
decltype(auto) visitScalarType(ScalarType t, F&& f) {
    switch (t) {
        case ScalarType::UInt8: return f(std::uint8_t{});
        case ScalarType::Int8: return f(std::int8_t{});
        case ScalarType::UInt16: return f(std::uint16_t{});
        case ScalarType::Int16: return f(std::int16_t{});
        case ScalarType::UInt32: return f(std::uint32_t{});
        case ScalarType::Int32: return f(std::int32_t{});
        case ScalarType::Float32: return f(float{});
        case ScalarType::Float64: return f(double{});
    }
    throw ValueError("unknown scalar type");
}

/// X(T) for each of the eight sample types, in visitScalarType's order: explicit template
/// instantiations of the stage kernels use it.
#define SHARPCT_FOR_EACH_SCALAR_TYPE(X) \
    X(std::uint8_t) X(std::int8_t) X(std::uint16_t) X(std::int16_t) X(std::uint32_t) \
    X(std::int32_t) X(float) X(double)

/// A dense volume: geometry, sample type, `components` samples per voxel (1 for a scalar
/// field, 3 for a gradient field with the component fastest), plus header metadata.
class Volume {
public:
    Volume() = default;
    Volume(const GridGeometry& geometry, ScalarType type, int components = 1);

    const GridGeometry& geometry() const { return mGeometry; }
    GridGeometry& geometry() { return mGeometry; }
    const Index3& dims() const { return mGeometry.dims; }
    ScalarType scalarType() const { return mType; }
    int components() const { return mComponents; }
    bool empty() const { return mBytes.size() == 0; }

    std::byte* bytes() { return mBytes.data(); }
    const std::byte* bytes() const { return mBytes.data(); }
    std::size_t byteCount() const { return mBytes.size(); }

    /// Typed access; throws ValueError if T is not the stored type.
    template <class T>
    T* data() {
        checkType(scalarTypeOf<T>());
        return reinterpret_cast<T*>(mBytes.data());
    }
    template <class T>
    const T* data() const {
        checkType(scalarTypeOf<T>());
        return reinterpret_cast<const T*>(mBytes.data());
    }

    /// Sample at vertex p, component c, converted to double (slow path; not for kernels).
    double valueAt(const Index3& p, int c = 0) const;
    void setValueAt(const Index3& p, double v, int c = 0);

    /// Where the volume came from (for messages and summaries).
    std::string sourcePath;
    /// Isovalue suggested by the file header (key "isovalue"), if any.
    std::optional<double> isovalueHint;
    /// Key/value pairs of the header (NRRD "key:=value" lines), kept for round trips.
    std::map<std::string, std::string> keyValues;

private:
    void checkType(ScalarType t) const;

    GridGeometry mGeometry;
    ScalarType mType = ScalarType::Float32;
    int mComponents = 1;
    detail::PageBuffer<std::byte> mBytes;  // zeroed pages, huge where offered
};

}  // namespace sharpct
