// CPU time of the calling thread: what a ray type's trace seconds sum over the worker
// threads. Unlike wall time it does not count the time the thread waited for a core, so
// per-ray-type rates stay meaningful on a loaded machine (and with more workers than cores).
#pragma once

#include <chrono>

#if defined(__unix__) || defined(__APPLE__)
#include <time.h>
#endif

namespace tandem {

inline double thread_cpu_seconds() {
#if defined(CLOCK_THREAD_CPUTIME_ID)
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);  // cannot fail for the calling thread's clock
    return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
#else
    // No per-thread clock here: wall time, which equals it on an otherwise idle core.
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
#endif
}

}  // namespace tandem
