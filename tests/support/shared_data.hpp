// The paper authors' test volumes, in ../shared/data/sharpiso-testdata beside the repository
// (SHARPCT_TESTDATA_DIR). A clone outside this workspace has no such folder: the tests that read
// it skip, saying why, and what they check is also checked on volumes the tests make.
#pragma once

#include <gtest/gtest.h>

#include <filesystem>

#define SHARPCT_REQUIRE_SHARED_DATA()                                                          \
    if (!std::filesystem::is_directory(SHARPCT_TESTDATA_DIR))                                  \
    GTEST_SKIP() << "needs the paper authors' test volumes in " << SHARPCT_TESTDATA_DIR         \
                 << ", absent (a clone outside the workspace)"
