// A hint to start loading a cache line that will be read soon. Traversals and builders
// are bound by the chain from one load to the next; issuing a load early lets it overlap
// the work in between. Nothing is read, so any address is allowed.
#pragma once

#include "../simd/isa.h"

#include <cstddef>
#include <cstdint>

namespace tandem {
TANDEM_ISA_BEGIN

inline void prefetch(const void* p) {
#if defined(__GNUC__) || defined(__clang__)
    __builtin_prefetch(p);
#else
    (void)p;
#endif
}

// The same hint for the line `bytes` past p, which may lie past the end of p's array: the
// address is computed as an integer, as pointer arithmetic out of the array would be
// undefined.
inline void prefetch_ahead(const void* p, std::size_t bytes) {
    prefetch(reinterpret_cast<const void*>(reinterpret_cast<std::uintptr_t>(p) + bytes));
}

TANDEM_ISA_END
}  // namespace tandem
