// A minimal fork-join loop over [0, count): chunks are handed out through one atomic
// counter that each worker touches once per chunk, never per item.
#pragma once

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstddef>
#include <exception>
#include <mutex>
#include <system_error>
#include <thread>
#include <vector>

namespace tandem {

inline unsigned hardware_threads() {
    const unsigned n = std::thread::hardware_concurrency();
    return n ? n : 1;
}

// Calls fn(begin, end, worker_index) on chunks of `chunk` items, with `threads` workers
// (0 = all cores). The calling thread is worker 0. Exceptions from any worker are
// rethrown in the caller after all workers stop.
template <class Fn>
void parallel_chunks(std::size_t count, std::size_t chunk, unsigned threads, Fn&& fn) {
    if (count == 0) return;
    if (threads == 0) threads = hardware_threads();
    chunk = std::max<std::size_t>(chunk, 1);
    const std::size_t chunks = (count + chunk - 1) / chunk;
    threads = static_cast<unsigned>(std::min<std::size_t>(threads, chunks));

    std::atomic<std::size_t> next{0};
    std::exception_ptr failure;
    std::mutex failure_mutex;
    auto worker = [&](unsigned index) {
        try {
            for (std::size_t c = next.fetch_add(1); c < chunks; c = next.fetch_add(1)) {
                const std::size_t begin = c * chunk;
                fn(begin, std::min(count, begin + chunk), index);
            }
        } catch (...) {
            const std::lock_guard<std::mutex> lock(failure_mutex);
            if (!failure) failure = std::current_exception();
            next.store(chunks);
        }
    };
    std::vector<std::thread> pool;
    pool.reserve(threads - 1);
    for (unsigned t = 1; t < threads; ++t) {
        try {
            pool.emplace_back(worker, t);
        } catch (const std::system_error&) {
            break;  // the system refused another thread: the ones running share the work
        }
    }
    worker(0);
    for (auto& th : pool) th.join();
    if (failure) std::rethrow_exception(failure);
}

// The machine's own ceiling for `threads`-way speedups: the wall seconds of `steps` steps
// of integer arithmetic on each of `threads` workers, which share nothing (no memory
// traffic, no atomics). With a perfect machine the time does not depend on `threads`; on a
// shared one, a core that the host gives to someone else, or clocks that drop when every
// core is busy, make it longer, and (1-thread time) / (N-thread time) * N is then the best
// speedup any code could have shown at that moment (`build.py bench` reports it beside the
// traces' speedups). Four independent chains per step, like a kernel's overlapping work.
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
    volatile std::uint64_t keep = results[0];  // the loops' results are used
    (void)keep;
    return std::chrono::duration<double>(stop - start).count();
}

}  // namespace tandem
