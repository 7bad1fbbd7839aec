// Picks the trace kernels at run time: the widest ISA compiled in that this CPU runs,
// unless TANDEM_ISA (or use_isa) asks for another.
#include <atomic>
#include <cstdlib>
#include <mutex>
#include <stdexcept>

#include "trace_kernels.h"

namespace tandem {

// One per kernel object CMakeLists.txt builds (trace_kernels.cpp).
#if defined(TANDEM_HAVE_ISA_GENERIC)
const TraceKernels& trace_kernels_generic();
#else
const TraceKernels& trace_kernels_sse42();
#endif
#if defined(TANDEM_HAVE_ISA_AVX2)
const TraceKernels& trace_kernels_avx2();
#endif
#if defined(TANDEM_HAVE_ISA_AVX512)
const TraceKernels& trace_kernels_avx512();
#endif

namespace {

struct CompiledIsa {
    const TraceKernels& (*kernels)();
    bool (*supported)();
};

bool always() { return true; }

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
// __builtin_cpu_supports reads CPUID and, for AVX and AVX-512, whether the OS saves the
// wider registers (XGETBV), so a "supported" ISA is one this process can run.
bool cpu_has_avx2() {
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && __builtin_cpu_supports("bmi") &&
           __builtin_cpu_supports("bmi2") && __builtin_cpu_supports("popcnt");
}
bool cpu_has_avx512() {
    return cpu_has_avx2() && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
           __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512dq") &&
           __builtin_cpu_supports("avx512cd");
}
#endif

// Baseline first, widest last.
std::vector<CompiledIsa> compiled_isas() {
    std::vector<CompiledIsa> isas;
#if defined(TANDEM_HAVE_ISA_GENERIC)
    isas.push_back({&trace_kernels_generic, &always});
#else
    isas.push_back({&trace_kernels_sse42, &always});
#endif
#if defined(TANDEM_HAVE_ISA_AVX2)
    isas.push_back({&trace_kernels_avx2, &cpu_has_avx2});
#endif
#if defined(TANDEM_HAVE_ISA_AVX512)
    isas.push_back({&trace_kernels_avx512, &cpu_has_avx512});
#endif
    return isas;
}

struct State {
    std::mutex mutex;
    std::atomic<const TraceKernels*> active{nullptr};
    std::string requested;
    std::string note;
};

State& state() {
    static State s;
    return s;
}

// The kernels for `name` ("auto" or empty: the widest supported); throws for an unknown
// or unsupported one.
const TraceKernels* resolve(const std::string& name) {
    const std::vector<CompiledIsa> isas = compiled_isas();
    if (name.empty() || name == "auto") {
        const TraceKernels* best = &isas.front().kernels();
        for (const CompiledIsa& isa : isas) {
            if (isa.supported()) best = &isa.kernels();
        }
        return best;
    }
    std::string names;
    for (const CompiledIsa& isa : isas) {
        if (name == isa.kernels().isa) {
            if (!isa.supported()) throw std::invalid_argument("this CPU cannot run the '" + name + "' kernels");
            return &isa.kernels();
        }
        names += std::string(names.empty() ? "" : ", ") + "'" + isa.kernels().isa + "'";
    }
    throw std::invalid_argument("unknown ISA '" + name + "' (this build has " + names + ", or 'auto')");
}

}  // namespace

const TraceKernels& active_trace_kernels() {
    State& s = state();
    if (const TraceKernels* k = s.active.load(std::memory_order_acquire)) return *k;
    const std::lock_guard<std::mutex> lock(s.mutex);
    if (!s.active.load()) {
        const char* env = std::getenv("TANDEM_ISA");
        s.requested = env ? env : "";
        try {
            s.active.store(resolve(s.requested));
        } catch (const std::invalid_argument& e) {
            // A bad environment variable must not stop the module: trace with the best
            // supported kernels and say why in isa_choice().note.
            s.note = std::string("TANDEM_ISA ignored: ") + e.what();
            s.active.store(resolve(""));
        }
    }
    return *s.active.load();
}

void use_isa(const std::string& isa) {
    const TraceKernels* kernels = resolve(isa);
    State& s = state();
    const std::lock_guard<std::mutex> lock(s.mutex);
    s.requested = isa == "auto" ? "" : isa;
    s.note.clear();
    s.active.store(kernels, std::memory_order_release);
}

IsaChoice isa_choice() {
    const TraceKernels& active = active_trace_kernels();
    State& s = state();
    const std::lock_guard<std::mutex> lock(s.mutex);
    IsaChoice choice;
    choice.active = active.isa;
    choice.requested = s.requested;
    choice.note = s.note;
    for (const CompiledIsa& isa : compiled_isas()) {
        choice.compiled.emplace_back(isa.kernels().isa);
        if (isa.supported()) choice.supported.emplace_back(isa.kernels().isa);
    }
    return choice;
}

}  // namespace tandem
