/// @file cli/options.hpp
/// @brief Option parsing shared by the sharpct subcommands (Boost.Program_options): the
///        algorithm parameters, INI config files and "x,y,z" triples.
#pragma once

#include "sharpct/grid.hpp"
#include "sharpct/io/reader.hpp"
#include "sharpct/pipeline.hpp"

#include <boost/program_options.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace sharpct::cli {

namespace po = boost::program_options;

/// Options of every algorithm parameter, with the defaults of `defaults` (Parameters(): the
/// CT method; eval takes Parameters::paper()). Names are the CLI's and the INI keys
/// (`alpha2 = 30` in a config file equals `--alpha2 30`).
/// A double option whose help shows its default as the shortest text that reads back as it
/// (0.1, not Boost's 0.10000000000000001).
po::typed_value<double>* realValue(double v);

po::options_description algorithmOptions(const Parameters& defaults = Parameters());

/// Fill `params` from parsed options (after notify).
void readAlgorithmOptions(const po::variables_map& vm, Parameters& params);

/// Parse command line + optional `--config FILE` (INI, same keys as the long options;
/// command-line values win). Throws ValueError/IoError with the config file's name.
po::variables_map parse(const std::vector<std::string>& args, const po::options_description& visible,
                        const po::positional_options_description& positional);

/// Options describing headerless raw input (--raw-dims, --raw-type, ...).
po::options_description rawInputOptions();
/// RawOptions from parsed options (dims all zero when --raw-dims is absent).
io::RawOptions readRawOptions(const po::variables_map& vm);

/// --spacing and --origin: the user's geometry for any input (TIFF stacks have no z spacing).
po::options_description geometryOptions();
/// The parsed --spacing (each in io::kMinSpacingMm .. kMaxSpacingMm) and --origin (finite);
/// throws ValueError naming the option.
void readGeometryOptions(const po::variables_map& vm, std::optional<Vec3d>& spacingMm,
                         std::optional<Vec3d>& originMm);

/// "256M", "2G", "512K" (binary multiples) or plain bytes; throws ValueError naming the option.
std::uint64_t parseByteSize(const std::string& text, const std::string& option);

/// "x,y,z" -> three numbers; throws ValueError naming the option.
Vec3d parseTriple(const std::string& text, const std::string& option);
Index3 parseIndexTriple(const std::string& text, const std::string& option);

}  // namespace sharpct::cli
