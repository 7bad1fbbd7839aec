// Cancelling a tree build from another thread: builders poll a flag and throw.
#pragma once

#include <atomic>
#include <stdexcept>

namespace tandem {

// Thrown by a build whose cancel flag was raised; nothing is kept of it.
struct BuildCancelled : std::runtime_error {
    BuildCancelled() : std::runtime_error("the tree build was cancelled") {}
};

// Throws BuildCancelled if `cancel` is set (a relaxed load: cheap enough to poll per node).
inline void throw_if_cancelled(const std::atomic<bool>* cancel) {
    if (cancel && cancel->load(std::memory_order_relaxed)) throw BuildCancelled();
}

}  // namespace tandem
