/// @file detail/assert.hpp
/// @brief SHARPCT_ASSERT for internal invariants (never for user input). Compiled in when the
///        build sets SHARPCT_ENABLE_ASSERTS (CMake option SHARPCT_ASSERTS).
#pragma once

#ifdef SHARPCT_ENABLE_ASSERTS
#include <cstdio>
#include <cstdlib>
#define SHARPCT_ASSERT(cond)                                                               \
    do {                                                                                   \
        if (!(cond)) {                                                                     \
            std::fprintf(stderr, "%s:%d: assertion failed: %s\n", __FILE__, __LINE__, #cond); \
            std::abort();                                                                  \
        }                                                                                  \
    } while (false)
#else
#define SHARPCT_ASSERT(cond) ((void)0)
#endif
