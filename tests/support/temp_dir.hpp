/// @file support/temp_dir.hpp
/// @brief TempDirTest: a fixture base giving each test a fresh folder, removed afterwards.
#pragma once

#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <string>
#include <system_error>
#include <utility>

namespace sharpct_test {

/// mDir is a fresh folder named after the prefix, the process and the test (so parallel
/// ctest jobs never share one), made before each test and removed after it.
class TempDirTest : public ::testing::Test {
protected:
    explicit TempDirTest(std::string prefix) : mPrefix(std::move(prefix)) {}

    void SetUp() override {
        const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
        // Typed and parameterised tests are named "Suite/0": no slashes in a folder name.
        std::string name = std::string(info->test_suite_name()) + "-" + info->name();
        std::replace(name.begin(), name.end(), '/', '_');
        mDir = std::filesystem::temp_directory_path() /
               (mPrefix + "-" + std::to_string(::getpid()) + "-" + name);
        std::filesystem::remove_all(mDir);
        std::filesystem::create_directories(mDir);
    }
    void TearDown() override {
        std::error_code ec;  // a test that left a read-only file behind still passes
        std::filesystem::remove_all(mDir, ec);
    }

    /// The path of `name` inside the folder.
    std::string file(const std::string& name) const { return (mDir / name).string(); }

    std::filesystem::path mDir;

private:
    std::string mPrefix;
};

}  // namespace sharpct_test
