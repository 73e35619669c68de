// Tests of brick.hpp: z-rings of any plane count address plane z at slot z mod planes.
#include "sharpct/brick.hpp"

#include <gtest/gtest.h>

using namespace sharpct;

TEST(Brick, PlaneSlotIsTheRemainderForAnyPlaneCount) {
    // The multiplication-based remainder against %, near 0 and near 2^32 (its stated range).
    for (const Index planes : {Index(1), Index(2), Index(3), Index(13), Index(16), Index(36),
                               Index(38), Index(1000), Index(65537), Index(4000000000)}) {
        const detail::PlaneSlot slot(planes);
        for (Index z = 0; z < 5000; ++z) ASSERT_EQ(slot(z), z % planes) << planes << " " << z;
        for (Index z = (Index(1) << 32) - 5000; z < (Index(1) << 32); ++z)
            ASSERT_EQ(slot(z), z % planes) << planes << " " << z;
    }
    EXPECT_EQ(detail::PlaneSlot()(123456789), 123456789);  // an ordinary array
}

TEST(Brick, RingOfThirteenPlanesKeepsTheLastThirteen) {
    const Box box{{0, 0, 0}, {3, 2, 100}};
    BoxArray<int> ring(box, 13, 0);
    EXPECT_EQ(ring.ringPlanes(), 13);
    EXPECT_EQ(ring.size(), 3u * 2u * 13u);
    for (Index z = 0; z < 100; ++z) {
        forEach(Box{{0, 0, z}, {3, 2, z + 1}}, [&](const Index3& p) { ring(p) = int(p.x + 10 * p.y + 100 * z); });
        // Every plane still held (the last 13) reads back what was written to it.
        for (Index back = 0; back < 13 && back <= z; ++back)
            forEach(Box{{0, 0, z - back}, {3, 2, z - back + 1}}, [&](const Index3& p) {
                ASSERT_EQ(ring(p), int(p.x + 10 * p.y + 100 * p.z));
            });
    }
    const BoxView<int> view = ring.view();
    EXPECT_EQ(view({2, 1, 99}), 2 + 10 + 9900);
}
