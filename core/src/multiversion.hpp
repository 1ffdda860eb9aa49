#pragma once
// Hot loops get an x86-64-v3 (AVX2 + FMA) clone beside the baseline one, picked at load time through an
// ifunc, so the binary stays portable while using the wider units where present. It marks definitions
// only: a declaration carrying it makes callers in other files name the clones.
// Not with clang, and not under the sanitizers: the loader resolves a shared library's ifuncs before the
// sanitizer's runtime is up (ThreadSanitizer crashes there), and instrumented clones would time nothing.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && !defined(__SANITIZE_ADDRESS__) && \
    !defined(__SANITIZE_THREAD__)
#define DNMAP_MULTIVERSION __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define DNMAP_MULTIVERSION
#endif
