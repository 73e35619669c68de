// INI config files as `run --config FILE` reads them, into every algorithm parameter and the
// validation a job applies.
#include "fuzz_support.hpp"

#include "../src/cli/options.hpp"
#include "sharpct/job.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    namespace po = boost::program_options;
    const sharpct_fuzz::InputFile input("input.ini", data, size);
    const std::string& path = input.path();
    po::options_description d("fuzz");
    d.add_options()("config", po::value<std::string>(), "INI file");
    d.add(sharpct::cli::algorithmOptions());
    try {
        const po::variables_map vm = sharpct::cli::parse({"--config", path}, d, {});
        sharpct::Parameters p;
        sharpct::cli::readAlgorithmOptions(vm, p);
        sharpct::validateParameters(p);
    } catch (const sharpct::Error&) {
    } catch (const po::error&) {  // the tool reports these as its own errors (exit 2)
    }
    return 0;
}
