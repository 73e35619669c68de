/// @file vector_clones.hpp
/// @brief The attribute that compiles a vector kernel for AVX2 as well as the baseline, chosen
///        once at load time by the CPU (the build itself stays portable).
///
/// The kernels are element-wise IEEE operations without contraction (ISO C++ mode keeps
/// -ffp-contract=off), so every clone gives the same bits. An AVX-512 (x86-64-v4) clone was
/// measured too: no faster on FINDRELIABLE or the normals (bench/README.md).
#pragma once

/// Not under ThreadSanitizer: the clones' resolver runs while the program is being loaded,
/// before TSan's runtime is, and TSan instruments it (the program crashes at start).
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && !defined(__SANITIZE_THREAD__)
#define SHARPCT_VECTOR_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define SHARPCT_VECTOR_CLONES
#endif
