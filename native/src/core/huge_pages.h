// Transparent huge pages for the builders' large arrays. A tree build writes tens of MB of
// fresh memory (conference's BVH: ~30 MB in four arrays) and, with 4 KiB pages, takes one
// page fault per 4 KiB: about 8,000 faults, 10-15 % of a one-thread BVH build, all of it
// in the kernel's fault path rather than in clearing the pages. Where the kernel
// only gives huge pages to memory that asks for them (transparent_hugepage=madvise, a
// common default), asking makes each fault map 2 MiB.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace tandem {

// Size of a transparent huge page on x86-64 and most arm64 kernels; on others the kernel
// simply ignores advice for ranges it cannot map with huge pages.
inline constexpr std::uintptr_t kHugePageBytes = std::uintptr_t{1} << 21;

// Advises the kernel to back the whole huge pages inside [data, data + bytes) with huge
// pages, before they are first written. Only memory the caller owns is named (the range
// is shrunk to huge page boundaries, never grown), and nothing changes for the program
// but speed: the advice has no effect where huge pages are off or unsupported, and
// failing is harmless, so its result is ignored. Small arrays are not worth a system call.
inline void advise_huge_pages([[maybe_unused]] const void* data, [[maybe_unused]] std::size_t bytes) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    const auto start = reinterpret_cast<std::uintptr_t>(data);
    const std::uintptr_t begin = (start + kHugePageBytes - 1) & ~(kHugePageBytes - 1);
    const std::uintptr_t end = (start + bytes) & ~(kHugePageBytes - 1);
    if (end > begin) madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
#endif
}

// reserve(count), with the new buffer advised before anything is written to it. (A
// buffer that was already large enough is advised again: harmless.)
template <class T>
void reserve_with_huge_pages(std::vector<T>& v, std::size_t count) {
    v.reserve(count);
    advise_huge_pages(v.data(), v.capacity() * sizeof(T));
}

}  // namespace tandem
