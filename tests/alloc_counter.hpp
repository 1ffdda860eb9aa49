#pragma once
// A counting global allocator for tests that bound what a decoder allocates: every operator new and delete
// of the program goes through malloc/free and is counted (bytes in use and the peak since a reset).
// Include it in exactly one source file of a test executable: it replaces the global operators.
#include <malloc.h>

#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <new>

namespace dnmap::testing_support {

inline std::atomic<size_t> g_alloc_live{0};
inline std::atomic<size_t> g_alloc_peak{0};

inline void note_alloc(void* p) {
  const size_t n = malloc_usable_size(p);
  const size_t live = g_alloc_live.fetch_add(n, std::memory_order_relaxed) + n;
  size_t peak = g_alloc_peak.load(std::memory_order_relaxed);
  while (live > peak && !g_alloc_peak.compare_exchange_weak(peak, live, std::memory_order_relaxed)) {
  }
}
inline void note_free(void* p) {
  if (p) g_alloc_live.fetch_sub(malloc_usable_size(p), std::memory_order_relaxed);
}

// The growth of the bytes in use over the scope's start, at its highest.
class PeakAllocation {
 public:
  PeakAllocation() : base_(g_alloc_live.load()) { g_alloc_peak.store(base_); }
  size_t growth() const {
    const size_t peak = g_alloc_peak.load();
    return peak > base_ ? peak - base_ : 0;
  }

 private:
  size_t base_;
};

inline void* counted_alloc(size_t n, size_t align) {
  void* p = align > alignof(std::max_align_t) ? std::aligned_alloc(align, (n + align - 1) / align * align)
                                              : std::malloc(n ? n : 1);
  if (!p) throw std::bad_alloc();
  note_alloc(p);
  return p;
}

}  // namespace dnmap::testing_support

void* operator new(size_t n) { return dnmap::testing_support::counted_alloc(n, 0); }
void* operator new[](size_t n) { return dnmap::testing_support::counted_alloc(n, 0); }
void* operator new(size_t n, std::align_val_t a) {
  return dnmap::testing_support::counted_alloc(n, static_cast<size_t>(a));
}
void* operator new[](size_t n, std::align_val_t a) {
  return dnmap::testing_support::counted_alloc(n, static_cast<size_t>(a));
}
void* operator new(size_t n, const std::nothrow_t&) noexcept {
  try {
    return dnmap::testing_support::counted_alloc(n, 0);
  } catch (...) {
    return nullptr;
  }
}
void* operator new[](size_t n, const std::nothrow_t&) noexcept {
  try {
    return dnmap::testing_support::counted_alloc(n, 0);
  } catch (...) {
    return nullptr;
  }
}
void operator delete(void* p) noexcept {
  dnmap::testing_support::note_free(p);
  std::free(p);
}
void operator delete[](void* p) noexcept {
  dnmap::testing_support::note_free(p);
  std::free(p);
}
void operator delete(void* p, size_t) noexcept {
  dnmap::testing_support::note_free(p);
  std::free(p);
}
void operator delete[](void* p, size_t) noexcept {
  dnmap::testing_support::note_free(p);
  std::free(p);
}
void operator delete(void* p, std::align_val_t) noexcept {
  dnmap::testing_support::note_free(p);
  std::free(p);
}
void operator delete[](void* p, std::align_val_t) noexcept {
  dnmap::testing_support::note_free(p);
  std::free(p);
}
void operator delete(void* p, size_t, std::align_val_t) noexcept {
  dnmap::testing_support::note_free(p);
  std::free(p);
}
void operator delete[](void* p, size_t, std::align_val_t) noexcept {
  dnmap::testing_support::note_free(p);
  std::free(p);
}
