/// @file cli/batch.hpp
/// @brief `sharpct run IN1 IN2 ... -o DIR` (or `--inputs-from LIST`): one run per volume, each
///        into its own folder DIR/<name>, and a record of what succeeded and failed
///        (DIR/batch.json, and a table on stderr).
///
/// Every volume is a complete run of its own (runJob, with its own all-or-nothing output
/// set), so a failed or cancelled volume leaves its folder as it was and the others are
/// unaffected. The batch folder is held for the whole batch (io::OutputSet's folder lock): a
/// second batch on it fails before it starts. batch.json is written last, under a temporary
/// name, whatever the outcome (it is the record of the outcome).
#pragma once

#include "sharpct/detail/engine_hooks.hpp"
#include "sharpct/interrupt.hpp"
#include "sharpct/job.hpp"

#include <filesystem>
#include <string>
#include <vector>

namespace sharpct::cli {

/// The folder name of an input inside the batch folder: a file's stem (`scan.nrrd`, `scan.h5:/ds`
/// -> `scan`), a TIFF folder's name, or a TIFF glob's folder name.
std::string batchFolderName(const std::string& input);

/// Inputs of a list file: one per line, surrounding blanks trimmed, empty lines and lines
/// starting with '#' skipped. Throws IoError naming the file if it cannot be read, ValueError
/// if it holds no input.
std::vector<std::string> readInputList(const std::filesystem::path& listFile);

struct BatchItem {
    std::string input;
    std::filesystem::path outputDir;
};

/// One item per input, in order, with its folder DIR/batchFolderName(input). Throws ValueError
/// naming both inputs when two would share a folder.
std::vector<BatchItem> planBatch(const std::vector<std::string>& inputs, const std::filesystem::path& dir);

struct BatchOptions {
    bool keepGoing = false;  ///< go on after a volume fails (else the rest are skipped)
    detail::EngineHooks hooks;  ///< the tool's testing aids, for every volume
};

/// Runs every item with `job` (input and outputDir replaced per item), writes DIR/batch.json
/// and gives the table to job.log (none without one). Returns 0 when every volume succeeded, 2 otherwise.
/// Every input's header is read first: one that fails throws (nothing is created), or with
/// keepGoing is recorded as failed and the others run.
/// `job.stream.interrupter` stops the batch: the running volume is cancelled, the rest skipped.
int runBatch(const std::vector<BatchItem>& items, const std::filesystem::path& dir, JobOptions job,
             const BatchOptions& options);

}  // namespace sharpct::cli
