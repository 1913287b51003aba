// Lazily zeroed per-node storage: arrays over a whole grid that cost memory only where they are written
// (docs/performance.md, "Grid memory"). Shared by the MPM grid, the heat grid, the multigrid levels and
// the implicit schemes' node index.
#pragma once
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <new>
#include <type_traits>
#include <vector>

namespace rheompm {

using std::size_t;

// Zeroed memory that becomes resident only where it is written: calloc takes large blocks as fresh pages
// from the kernel, which maps them at the first write (reads of untouched pages see zeros), and resize()
// leaves elements to those zeros instead of writing them. The grid's nodes live in it, so a large domain
// costs memory only in the blocks particles reach (docs/performance.md, "Grid memory").
template <class T>
struct LazyZeroAllocator {
  using value_type = T;
  LazyZeroAllocator() = default;
  template <class U>
  LazyZeroAllocator(const LazyZeroAllocator<U>&) {}
  T* allocate(size_t n) {
    // calloc aligns to 16 bytes; T may ask for more (a node is aligned to its cache line). The block
    // starts before the aligned address, which is stored just below it.
    constexpr size_t align = alignof(T) > alignof(void*) ? alignof(T) : alignof(void*);
    char* raw = static_cast<char*>(std::calloc(1, n * sizeof(T) + align + sizeof(void*)));
    if (!raw) throw std::bad_alloc();
    const uintptr_t start = (reinterpret_cast<uintptr_t>(raw) + sizeof(void*) + align - 1) & ~uintptr_t(align - 1);
    reinterpret_cast<void**>(start)[-1] = raw;
    return reinterpret_cast<T*>(start);
  }
  void deallocate(T* p, size_t) { std::free(reinterpret_cast<void**>(p)[-1]); }
  template <class U>
  void construct(U*) noexcept {  // value-initialization: calloc's zeros already are the value
    static_assert(std::is_trivial<U>::value, "only for types whose all-zero bytes are their value-initialized state");
  }
  template <class U, class... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(static_cast<Args&&>(args)...);
  }
  template <class U>
  bool operator==(const LazyZeroAllocator<U>&) const { return true; }
  template <class U>
  bool operator!=(const LazyZeroAllocator<U>&) const { return false; }
};

template <class T>
using LazyZeroVector = std::vector<T, LazyZeroAllocator<T>>;

// v becomes n zeros in fresh lazily zeroed memory (not resident until written). vector::assign(n, 0) would
// write every zero, and resize() after clear() would reuse the old storage with its stale values.
template <class T>
void lazy_zero_reset(LazyZeroVector<T>& v, size_t n) {
  LazyZeroVector<T>(n).swap(v);
}

}  // namespace rheompm
