#include "sharpct/io/plane_window.hpp"

#include "sharpct/error.hpp"

#include <string>

namespace sharpct::io {

namespace {

class PlaneWindowReader final : public VolumeReader {
public:
    PlaneWindowReader(std::unique_ptr<VolumeReader> source, const Index3& lo)
        : mSource(std::move(source)), mLo(lo) {}

    void readBox(const Box& box, void* out) override {
        if (!mInfo.geometry.vertexBox().contains(box) || box.empty())
            throw ValueError(mInfo.sourcePath + ": box outside the plane window");
        mSource->readBox({box.lo + mLo, box.hi + mLo}, out);
        mBytesRead = mSource->bytesRead();
    }

    void setInfo(const VolumeInfo& info) { mInfo = info; }

private:
    std::unique_ptr<VolumeReader> mSource;
    Index3 mLo;
};

}  // namespace

std::unique_ptr<VolumeReader> boxWindow(std::unique_ptr<VolumeReader> source, const Box& box) {
    VolumeInfo info = source->info();
    const Index3 n = info.geometry.dims, size = box.size();
    if (!info.geometry.vertexBox().contains(box) || size.x < 2 || size.y < 2 || size.z < 2)
        throw ValueError(info.sourcePath + ": window x[" + std::to_string(box.lo.x) + "," + std::to_string(box.hi.x) +
                         ") y[" + std::to_string(box.lo.y) + "," + std::to_string(box.hi.y) + ") z[" +
                         std::to_string(box.lo.z) + "," + std::to_string(box.hi.z) + ") is not 2 or more of its " +
                         std::to_string(n.x) + "x" + std::to_string(n.y) + "x" + std::to_string(n.z) + " vertices a side");
    info.geometry.dims = size;
    info.geometry.indexBase = info.geometry.indexBase + box.lo;
    auto r = std::make_unique<PlaneWindowReader>(std::move(source), box.lo);
    r->setInfo(info);
    return r;
}

std::unique_ptr<VolumeReader> planeWindow(std::unique_ptr<VolumeReader> source, Index z0, Index z1) {
    const Index3 n = source->info().geometry.dims;
    return boxWindow(std::move(source), {{0, 0, z0}, {n.x, n.y, z1}});
}

}  // namespace sharpct::io
