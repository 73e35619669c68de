/// @file support/run_tool.hpp
/// @brief Runs a shell command line (the sharpct tool, usually) and returns its exit code and
///        stderr, for end-to-end tests.
#pragma once

#include "support/slurp.hpp"

#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <string>

namespace sharpct_test {

struct ToolResult {
    int exitCode;     ///< the command's exit status; -1 if it did not exit normally
    std::string err;  ///< what it wrote to stderr
};

/// Runs `commandLine` through the shell with stdout discarded and stderr captured in a file
/// of `scratch` (removed afterwards).
inline ToolResult runTool(const std::string& commandLine, const std::filesystem::path& scratch) {
    const std::filesystem::path err = scratch / "stderr.txt";
    const int status = std::system((commandLine + " >/dev/null 2>" + err.string()).c_str());
    ToolResult r{WIFEXITED(status) ? WEXITSTATUS(status) : -1, slurp(err)};
    std::filesystem::remove(err);
    return r;
}

}  // namespace sharpct_test
