#include "sharpct/io/plane_window.hpp"

#include "sharpct/error.hpp"

#include <string>

namespace sharpct::io {

namespace {

class PlaneWindowReader final : public VolumeReader {
public:
    PlaneWindowReader(std::unique_ptr<VolumeReader> source, Index z0)
        : mSource(std::move(source)), mZ0(z0) {}

    void readBox(const Box& box, void* out) override {
        if (!mInfo.geometry.vertexBox().contains(box) || box.empty())
            throw ValueError(mInfo.sourcePath + ": box outside the plane window");
        mSource->readBox({{box.lo.x, box.lo.y, box.lo.z + mZ0}, {box.hi.x, box.hi.y, box.hi.z + mZ0}}, out);
        mBytesRead = mSource->bytesRead();
    }

    void setInfo(const VolumeInfo& info) { mInfo = info; }

private:
    std::unique_ptr<VolumeReader> mSource;
    Index mZ0;
};

}  // namespace

std::unique_ptr<VolumeReader> planeWindow(std::unique_ptr<VolumeReader> source, Index z0, Index z1) {
    VolumeInfo info = source->info();
    const Index nz = info.geometry.dims.z;
    if (z0 < 0 || z1 > nz || z1 - z0 < 2)
        throw ValueError(info.sourcePath + ": plane window [" + std::to_string(z0) + ", " +
                         std::to_string(z1) + ") is not 2 or more of its " + std::to_string(nz) + " planes");
    info.geometry.dims.z = z1 - z0;
    info.geometry.indexBase.z += z0;
    auto r = std::make_unique<PlaneWindowReader>(std::move(source), z0);
    r->setInfo(info);
    return r;
}

}  // namespace sharpct::io
