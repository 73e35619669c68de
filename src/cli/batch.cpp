#include "batch.hpp"

#include "sharpct/error.hpp"
#include "sharpct/io/output_set.hpp"
#include "sharpct/io/reader.hpp"
#include "sharpct/version.hpp"

#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>

namespace sharpct::cli {

namespace fs = std::filesystem;

std::string batchFolderName(const std::string& input) {
    std::string path = input;
    // An HDF5 spec names a dataset after the file: file.h5:/group/ds.
    for (const char* ext : {".h5:", ".hdf5:", ".H5:"})
        if (const std::size_t at = path.find(ext); at != std::string::npos)
            path = path.substr(0, at + std::char_traits<char>::length(ext) - 1);
    while (path.size() > 1 && path.back() == '/') path.pop_back();
    fs::path p(path);
    if (path.find_first_of("*?[") != std::string::npos) p = p.parent_path();  // a TIFF glob
    const std::string name = fs::is_directory(p) ? p.filename().string() : p.stem().string();
    if (name.empty() || name == "." || name == "..")
        throw ValueError(input + ": cannot name a batch folder after this input");
    return name;
}

std::vector<std::string> readInputList(const fs::path& listFile) {
    std::ifstream in(listFile);
    if (!in) throw IoError(listFile.string() + ": cannot open the input list");
    std::vector<std::string> inputs;
    for (std::string line; std::getline(in, line);) {
        const std::size_t b = line.find_first_not_of(" \t\r"), e = line.find_last_not_of(" \t\r");
        if (b == std::string::npos || line[b] == '#') continue;
        inputs.push_back(line.substr(b, e - b + 1));
    }
    if (in.bad()) throw IoError(listFile.string() + ": read error");
    if (inputs.empty()) throw ValueError(listFile.string() + ": the input list names no volume");
    return inputs;
}

std::vector<BatchItem> planBatch(const std::vector<std::string>& inputs, const fs::path& dir) {
    std::vector<BatchItem> items;
    std::map<std::string, std::string> byName;
    for (const std::string& input : inputs) {
        const std::string name = batchFolderName(input);
        if (const auto [it, fresh] = byName.emplace(name, input); !fresh)
            throw ValueError("inputs '" + it->second + "' and '" + input + "' would both write to " +
                             (dir / name).string() + "; run them as separate batches");
        items.push_back({input, dir / name});
    }
    return items;
}

namespace {

struct Outcome {
    std::string status = "skipped";  ///< ok, failed, cancelled, skipped
    std::string error;
    double seconds = 0.0;
    nlohmann::json counts;
};

/// One volume of the batch; exceptions become its outcome, except a signal's, which stops the
/// batch (the caller marks the rest skipped).
Outcome runItem(const BatchItem& item, JobOptions job, const detail::EngineHooks& hooks) {
    job.input = item.input;
    job.outputDir = item.outputDir;
    Outcome o;
    const auto t0 = std::chrono::steady_clock::now();
    try {
        const JobReport report = detail::runJob(job, hooks);
        o.status = "ok";
        o.counts = report.summary["counts"];
    } catch (const Cancelled& e) {
        o.status = "cancelled";
        o.error = e.what();
    } catch (const Error& e) {
        o.status = "failed";
        o.error = e.what();
    } catch (const std::bad_alloc&) {
        o.status = "failed";
        o.error = item.input + ": out of memory (give a --memory-limit below the memory free)";
    }
    o.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return o;
}

void printTable(const std::vector<BatchItem>& items, const std::vector<Outcome>& outcomes,
                const fs::path& record, const std::function<void(const std::string&)>& log) {
    std::size_t ok = 0, width = 0;
    for (std::size_t i = 0; i < items.size(); ++i) {
        ok += outcomes[i].status == "ok";
        width = std::max(width, items[i].input.size());
    }
    log("sharpct: batch of " + std::to_string(items.size()) + ": " + std::to_string(ok) + " succeeded, " +
        std::to_string(items.size() - ok) + " not -> " + record.string());
    for (std::size_t i = 0; i < items.size(); ++i) {
        const Outcome& o = outcomes[i];
        char head[64];
        std::snprintf(head, sizeof head, "  %-9s %6.1f s  ", o.status.c_str(), o.seconds);
        std::ostringstream line;
        line << head << items[i].input << std::string(width - items[i].input.size(), ' ') << "  ";
        if (o.status == "ok")
            line << o.counts["features"] << " features (" << o.counts["features_edge"] << " edge, "
                 << o.counts["features_corner"] << " corner) -> " << items[i].outputDir.string();
        else
            line << o.error;
        log(line.str());
    }
}

void writeRecord(const std::vector<BatchItem>& items, const std::vector<Outcome>& outcomes,
                 io::OutputSet& outputs) {
    nlohmann::json j;
    j["sharpct_version"] = version();
    j["volumes"] = nlohmann::json::array();
    std::map<std::string, int> tally;
    for (std::size_t i = 0; i < items.size(); ++i) {
        const Outcome& o = outcomes[i];
        nlohmann::json v = {{"input", items[i].input}, {"output", items[i].outputDir.string()},
                            {"status", o.status}, {"seconds", o.seconds}};
        if (!o.error.empty()) v["error"] = o.error;
        if (o.status == "ok") v["counts"] = o.counts;
        j["volumes"].push_back(v);
        ++tally[o.status];
    }
    for (const char* s : {"ok", "failed", "cancelled", "skipped"}) j["summary"][s] = tally[s];
    const fs::path tmp = outputs.add("batch.json");
    std::ofstream out(tmp);
    out << j.dump(2) << "\n";
    out.close();
    if (!out) throw IoError(io::publicPath(tmp).string() + ": cannot write");
}

}  // namespace

int runBatch(const std::vector<BatchItem>& items, const fs::path& dir, JobOptions job,
             const BatchOptions& options) {
    // Every header is read before the first volume runs: a typo in the last name fails the
    // batch at once (or, going on, only that volume), not after hours of work.
    std::vector<Outcome> outcomes(items.size());
    for (std::size_t i = 0; i < items.size(); ++i) {
        try {
            io::openVolume(items[i].input, job.raw, job.spacingMm, job.originMm);
        } catch (const Error& e) {
            if (!options.keepGoing) throw;
            outcomes[i].status = "failed";
            outcomes[i].error = e.what();
        }
    }
    std::error_code ec;
    fs::create_directories(dir, ec);  // so that its lock is taken now, not at the end
    if (ec) throw IoError(dir.string() + ": cannot create the batch folder: " + ec.message());
    io::OutputSet record(dir);
    record.setRecord("batch.json", {"batch.json"});
    record.claimExistingFolder();  // a second batch on this folder stops here
    for (std::size_t i = 0; i < items.size(); ++i) {
        if (outcomes[i].status == "failed") continue;  // its header failed
        outcomes[i] = runItem(items[i], job, options.hooks);
        if (outcomes[i].status == "cancelled") break;
        if (outcomes[i].status == "failed" && !options.keepGoing) break;
    }
    writeRecord(items, outcomes, record);
    record.commit();
    if (job.log) printTable(items, outcomes, dir / "batch.json", job.log);
    for (const Outcome& o : outcomes)
        if (o.status != "ok") return 2;
    return 0;
}

}  // namespace sharpct::cli
