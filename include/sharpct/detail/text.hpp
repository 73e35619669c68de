/// @file detail/text.hpp
/// @brief Small, locale-independent text helpers for the header parsers and writers of the
///        volume formats (VGI, MetaImage, NRRD, TIFF, raw options).
#pragma once

#include <cctype>
#include <charconv>
#include <cstdint>
#include <cstdio>
#include <initializer_list>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

namespace sharpct::detail {

inline std::string trim(std::string_view s) {
    std::size_t b = 0, e = s.size();
    while (b < e && std::isspace(static_cast<unsigned char>(s[b]))) ++b;
    while (e > b && std::isspace(static_cast<unsigned char>(s[e - 1]))) --e;
    return std::string(s.substr(b, e - b));
}

inline std::string toLower(std::string s) {
    for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return s;
}

inline std::vector<std::string> splitWhitespace(std::string_view s) {
    std::vector<std::string> out;
    std::size_t i = 0;
    while (i < s.size()) {
        while (i < s.size() && std::isspace(static_cast<unsigned char>(s[i]))) ++i;
        const std::size_t b = i;
        while (i < s.size() && !std::isspace(static_cast<unsigned char>(s[i]))) ++i;
        if (i > b) out.emplace_back(s.substr(b, i - b));
    }
    return out;
}

/// Lowercase words separated by single blanks: "Unsigned  Short" -> "unsigned short".
inline std::string normalizeWords(std::string_view s) {
    std::string out;
    for (const std::string& w : splitWhitespace(s)) {
        if (!out.empty()) out += ' ';
        out += toLower(w);
    }
    return out;
}

/// The whole of `s` as a number (from_chars: independent of the C locale); a leading '+' is
/// accepted.
inline bool parseDouble(std::string_view s, double& out) {
    if (!s.empty() && s.front() == '+') s.remove_prefix(1);
    if (s.empty()) return false;
    const auto r = std::from_chars(s.data(), s.data() + s.size(), out);
    return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

inline bool parseInt64(std::string_view s, std::int64_t& out) {
    if (!s.empty() && s.front() == '+') s.remove_prefix(1);
    if (s.empty()) return false;
    const auto r = std::from_chars(s.data(), s.data() + s.size(), out);
    return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

/// %.17g: reads back to the same double.
inline std::string formatDouble(double v) {
    char buf[40];
    std::snprintf(buf, sizeof buf, "%.17g", v);
    return buf;
}

/// Quote a piece of a file for a message, anything unprintable shown as '?'.
inline std::string excerpt(std::string_view s, std::size_t maxLen = 60) {
    std::string out = "'";
    for (std::size_t i = 0; i < s.size() && i < maxLen; ++i) {
        const auto c = static_cast<unsigned char>(s[i]);
        out += (c >= 32 && c < 127) ? static_cast<char>(c) : '?';
    }
    if (s.size() > maxLen) out += "...";
    return out + "'";
}

/// Millimetres per unit of a length unit as headers write it (case ignored): mm, millimeter(s),
/// millimetre(s); um, µm (UTF-8 or Latin-1), micron(s), micrometer(s), micrometre(s); nm; cm;
/// m, meter(s), metre(s); in, inch. 0 for anything else.
inline double millimetresPerUnit(std::string_view unit) {
    std::string u;
    for (char c : unit) u += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    const auto any = [&u](std::initializer_list<const char*> names) {
        for (const char* n : names)
            if (u == n) return true;
        return false;
    };
    if (any({"mm", "millimeter", "millimeters", "millimetre", "millimetres"})) return 1.0;
    if (any({"um", "\xc2\xb5m", "\xb5m", "\xce\xbcm", "micron", "microns", "micrometer",
             "micrometers", "micrometre", "micrometres"}))
        return 1e-3;
    if (any({"nm", "nanometer", "nanometers", "nanometre", "nanometres"})) return 1e-6;
    if (any({"cm", "centimeter", "centimeters", "centimetre", "centimetres"})) return 10.0;
    if (any({"m", "meter", "meters", "metre", "metres"})) return 1000.0;
    if (any({"in", "inch", "inches"})) return 25.4;
    return 0.0;
}

}  // namespace sharpct::detail
