#include "sharpct/volume.hpp"

#include <cstring>

namespace sharpct {

std::size_t scalarSize(ScalarType t) {
    return visitScalarType(t, [](auto v) { return sizeof(v); });
}

const char* scalarTypeName(ScalarType t) {
    switch (t) {
        case ScalarType::UInt8: return "uint8";
        case ScalarType::Int8: return "int8";
        case ScalarType::UInt16: return "uint16";
        case ScalarType::Int16: return "int16";
        case ScalarType::UInt32: return "uint32";
        case ScalarType::Int32: return "int32";
        case ScalarType::Float32: return "float";
        case ScalarType::Float64: return "double";
    }
    return "unknown";
}

ScalarType scalarTypeFromName(const std::string& name) {
    for (ScalarType t : {ScalarType::UInt8, ScalarType::Int8, ScalarType::UInt16,
                         ScalarType::Int16, ScalarType::UInt32, ScalarType::Int32,
                         ScalarType::Float32, ScalarType::Float64}) {
        if (name == scalarTypeName(t)) return t;
    }
    if (name == "float32") return ScalarType::Float32;
    if (name == "float64") return ScalarType::Float64;
    throw ValueError("unknown sample type '" + name +
                     "' (expected uint8, int8, uint16, int16, uint32, int32, float or double)");
}

Volume::Volume(const GridGeometry& geometry, ScalarType type, int components)
    : mGeometry(geometry), mType(type), mComponents(components) {
    if (geometry.dims.x <= 0 || geometry.dims.y <= 0 || geometry.dims.z <= 0)
        throw ValueError("volume dimensions must be positive");
    if (components <= 0) throw ValueError("volume components must be positive");
    mBytes = detail::PageBuffer<std::byte>(static_cast<std::size_t>(geometry.dims.volume()) *
                                               static_cast<std::size_t>(components) * scalarSize(type),
                                           std::byte{0});
}

void Volume::checkType(ScalarType t) const {
    if (t != mType)
        throw ValueError(std::string("volume holds ") + scalarTypeName(mType) +
                         " samples, accessed as " + scalarTypeName(t));
}

double Volume::valueAt(const Index3& p, int c) const {
    const std::size_t i =
        static_cast<std::size_t>(mGeometry.linearVertex(p)) * mComponents + c;
    return visitScalarType(mType, [&](auto tag) {
        using T = decltype(tag);
        T v;
        std::memcpy(&v, mBytes.data() + i * sizeof(T), sizeof(T));
        return static_cast<double>(v);
    });
}

void Volume::setValueAt(const Index3& p, double v, int c) {
    const std::size_t i =
        static_cast<std::size_t>(mGeometry.linearVertex(p)) * mComponents + c;
    visitScalarType(mType, [&](auto tag) {
        using T = decltype(tag);
        const T t = static_cast<T>(v);
        std::memcpy(mBytes.data() + i * sizeof(T), &t, sizeof(T));
        return 0;
    });
}

}  // namespace sharpct
