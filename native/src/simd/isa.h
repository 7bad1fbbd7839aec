// Which instruction set the code being compiled targets. The trace kernels are compiled
// once per ISA from one source (native/src/scene/trace_kernels.cpp); everything those
// kernels define inline -- the SIMD wrapper, the triangle tests, the traversals -- lives in
// an inline namespace named after the ISA, so the SSE4.2, AVX2 and AVX-512 copies are
// distinct symbols and the linker can never hand one ISA's code to another's caller
// (Embree keeps its kernels apart the same way). Code outside the kernels sees the
// baseline copy under the usual names.
#pragma once

#ifndef TANDEM_ISA
#define TANDEM_ISA sse42  // the baseline every x86-64-v2 CPU runs; "generic" elsewhere
#endif

#define TANDEM_ISA_BEGIN inline namespace TANDEM_ISA {
#define TANDEM_ISA_END }
