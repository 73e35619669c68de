/// @file error.hpp
/// @brief The exception family of sharpct. Library code throws these on bad input and never
///        exits; the command-line tool turns them into one message and exit code 2.
#pragma once

#include <stdexcept>
#include <string>

namespace sharpct {

/// Base of every error sharpct reports to a user.
class Error : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

/// A file could not be opened, read or written (message names the file).
class IoError : public Error {
public:
    using Error::Error;
};

/// A file was readable but its contents are not what the format requires (message names the
/// file and says what was expected versus found).
class FormatError : public Error {
public:
    using Error::Error;
};

/// A parameter or data value is out of its valid range (e.g. an isovalue outside the data).
class ValueError : public Error {
public:
    using Error::Error;
};

/// The run was stopped through its Interrupter (interrupt.hpp); nothing was written.
class Cancelled : public Error {
public:
    using Error::Error;
};

}  // namespace sharpct
