// The batch trace entry points of one instruction set, and the choice among them at run
// time: the best ISA this CPU supports, or the one TANDEM_ISA (sse42|avx2|avx512) names.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "../accel/stats.h"
#include "../core/ray.h"
#include "scene.h"

namespace tandem {

struct TraceKernels {
    const char* isa;  // "sse42", "avx2", "avx512" or "generic"
    int wide_packet_width;  // rays in a TraceMode::Wide packet: 16, 8 or 4
    void (*intersect_span)(const Scene&, std::span<const Ray>, std::span<Hit>, TreeKind, TraceMode, unsigned,
                           TraceStats&, unsigned);
    void (*occluded_span)(const Scene&, std::span<const Ray>, std::span<std::uint8_t>, TreeKind, TraceMode, unsigned,
                          TraceStats&, unsigned);
    void (*intersect_arrays)(const Scene&, const RayArrays&, const HitArrays&, TreeKind, TraceMode, unsigned,
                             TraceStats&, unsigned);
    void (*occluded_arrays)(const Scene&, const RayArrays&, bool*, TreeKind, TraceMode, unsigned, TraceStats&,
                            unsigned);
    // The sampler's points of many streams (render/sampler.h): sample k is point index[k]
    // of the replica (shuffle[k], scramble_x[k], scramble_y[k]). Integer hashing that runs
    // as many lanes wide as the ISA has (SampleBatch, render/sample_batch.h, draws with it).
    void (*sample_points)(const std::uint32_t* shuffle, const std::uint32_t* scramble_x, const std::uint32_t* scramble_y,
                          const std::uint32_t* index, std::size_t count, float* sx, float* sy);
};

// What the process traces with, and why.
struct IsaChoice {
    std::string active;                 // the kernels in use
    std::string requested;              // TANDEM_ISA or use_isa(), empty for automatic
    std::vector<std::string> compiled;  // kernels in this build, baseline first
    std::vector<std::string> supported; // those this CPU can run
    std::string note;                   // why the request was not honoured, if it was not
};

// The kernels in use (chosen on first call from the CPU and TANDEM_ISA).
const TraceKernels& active_trace_kernels();
IsaChoice isa_choice();
// Switches every later trace to `isa` ("auto" for the best supported); throws
// std::invalid_argument for an ISA that is not compiled in or that this CPU lacks.
void use_isa(const std::string& isa);

}  // namespace tandem
