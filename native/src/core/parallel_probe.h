// A reference for thread speedups: work that shares no memory between threads, timed on
// 1 and on N threads (`build.py bench` reports its speedup beside the traces'). With a
// perfect machine its time does not depend on the thread count; on a shared one, a core the
// host gives to someone else, or clocks that drop when every core is busy, make it longer.
// It is limited by the integer multiplier, the traces by memory latency, so it is a
// reference for the moment, not a bound (hyperthreads sharing a core would halve it).
#pragma once

#include <chrono>
#include <cstdint>
#include <vector>

#include "parallel.h"

namespace tandem {

// Most steps a probe takes: about 20 s per thread here, as the call cannot be interrupted.
constexpr std::uint64_t kMaxProbeSteps = 16'000'000'000ull;

// The wall seconds of `steps` steps of integer arithmetic on each of `threads` workers
// (0 = all cores). Four independent chains per step, like a kernel's overlapping work.
inline double parallel_probe_seconds(unsigned threads, std::uint64_t steps) {
    if (threads == 0) threads = hardware_threads();
    std::vector<std::uint64_t> results(threads);
    const auto start = std::chrono::steady_clock::now();
    parallel_chunks(threads, 1, threads, [&](std::size_t begin, std::size_t, unsigned) {
        // Knuth's MMIX LCG constants: full period, and no step the compiler can fold.
        std::uint64_t a = begin + 1, b = begin + 2, c = begin + 3, d = begin + 4;
        for (std::uint64_t i = 0; i < steps; ++i) {
            a = a * 6364136223846793005ull + 1442695040888963407ull;
            b = b * 6364136223846793005ull + 1442695040888963407ull;
            c = c * 6364136223846793005ull + 1442695040888963407ull;
            d = d * 6364136223846793005ull + 1442695040888963407ull;
        }
        results[begin] = a ^ b ^ c ^ d;  // one write per worker, after its loop
    });
    const auto stop = std::chrono::steady_clock::now();
    std::uint64_t all = 0;
    for (std::uint64_t r : results) all ^= r;
    volatile std::uint64_t keep = all;  // every worker's result is used, so no loop is dropped
    (void)keep;
    return std::chrono::duration<double>(stop - start).count();
}

}  // namespace tandem
