// 8- and 16-wide SIMD values for the wide packet kernels: vfloat8 / vbool8 on AVX2 and
// vfloat16 / vbool16 on AVX-512, each compiled only into the kernels of its ISA
// (TANDEM_ISA_AVX2, TANDEM_ISA_AVX512; see scene/trace_kernels.cpp). The same interface
// and the same per-lane semantics as vfloat4 (vfloat4.h): plain IEEE operations, no
// fused multiply-add, min/max and compares with vfloat4's NaN behaviour, so a lane of a
// wide packet computes bit for bit what a 4-wide lane or the scalar code computes.
// `vfloatw` is the widest type of the ISA being compiled (vfloat4 where there is none).
#pragma once

#include "vfloat4.h"

#if defined(TANDEM_ISA_AVX2) || defined(TANDEM_ISA_AVX512)
#include <immintrin.h>
#endif

namespace tandem {
TANDEM_ISA_BEGIN

#if defined(TANDEM_ISA_AVX512)

struct vbool16 {
    __mmask16 m;
    vbool16() = default;
    TANDEM_SIMD_INLINE explicit vbool16(__mmask16 v, int /*tag*/) : m(v) {}
    TANDEM_SIMD_INLINE explicit vbool16(bool b) : m(b ? 0xFFFF : 0) {}
    TANDEM_SIMD_INLINE static vbool16 from_bits(int bits) { return vbool16(static_cast<__mmask16>(bits), 0); }
    TANDEM_SIMD_INLINE int bits() const { return static_cast<int>(m); }
    TANDEM_SIMD_INLINE bool any() const { return m != 0; }
    TANDEM_SIMD_INLINE bool all() const { return m == 0xFFFF; }
    TANDEM_SIMD_INLINE bool none() const { return m == 0; }
    TANDEM_SIMD_INLINE bool operator[](int i) const { return (m >> i) & 1; }
    TANDEM_SIMD_INLINE friend vbool16 operator&(vbool16 a, vbool16 b) { return from_bits(a.m & b.m); }
    TANDEM_SIMD_INLINE friend vbool16 operator|(vbool16 a, vbool16 b) { return from_bits(a.m | b.m); }
    TANDEM_SIMD_INLINE friend vbool16 operator^(vbool16 a, vbool16 b) { return from_bits(a.m ^ b.m); }
    TANDEM_SIMD_INLINE friend vbool16 andnot(vbool16 a, vbool16 b) { return from_bits(a.m & ~b.m); }  // a & ~b
};

struct vfloat16 {
    using Mask = vbool16;
    static constexpr int kWidth = 16;
    __m512 m;
    vfloat16() = default;
    TANDEM_SIMD_INLINE explicit vfloat16(__m512 v) : m(v) {}
    TANDEM_SIMD_INLINE vfloat16(float s) : m(_mm512_set1_ps(s)) {}  // NOLINT: broadcast
    TANDEM_SIMD_INLINE static vfloat16 load(const float* p) { return vfloat16(_mm512_loadu_ps(p)); }
    // Lanes 4k..4k+3 from parts[k], in registers: storing 4-lane values and loading them
    // as one 16-lane value would stall on store forwarding.
    TANDEM_SIMD_INLINE static vfloat16 join(const vfloat4 (&parts)[4]) {
        const __m512 low = _mm512_insertf32x4(_mm512_castps128_ps512(parts[0].m), parts[1].m, 1);
        const __m512 high = _mm512_insertf32x4(_mm512_castps128_ps512(parts[2].m), parts[3].m, 1);
        return vfloat16(_mm512_shuffle_f32x4(low, high, _MM_SHUFFLE(1, 0, 1, 0)));
    }
    TANDEM_SIMD_INLINE void store(float* p) const { _mm512_storeu_ps(p, m); }
    TANDEM_SIMD_INLINE float operator[](int i) const {
        alignas(64) float v[16];
        _mm512_store_ps(v, m);
        return v[i];
    }
    TANDEM_SIMD_INLINE friend vfloat16 operator+(vfloat16 a, vfloat16 b) { return vfloat16(_mm512_add_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vfloat16 operator-(vfloat16 a, vfloat16 b) { return vfloat16(_mm512_sub_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vfloat16 operator*(vfloat16 a, vfloat16 b) { return vfloat16(_mm512_mul_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vfloat16 operator/(vfloat16 a, vfloat16 b) { return vfloat16(_mm512_div_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vfloat16 operator-(vfloat16 a) {
        return vfloat16(_mm512_castsi512_ps(_mm512_xor_si512(_mm512_castps_si512(a.m), _mm512_set1_epi32(INT32_MIN))));
    }
    TANDEM_SIMD_INLINE friend vbool16 operator<(vfloat16 a, vfloat16 b) { return vbool16(_mm512_cmp_ps_mask(a.m, b.m, _CMP_LT_OQ), 0); }
    TANDEM_SIMD_INLINE friend vbool16 operator<=(vfloat16 a, vfloat16 b) { return vbool16(_mm512_cmp_ps_mask(a.m, b.m, _CMP_LE_OQ), 0); }
    TANDEM_SIMD_INLINE friend vbool16 operator>(vfloat16 a, vfloat16 b) { return vbool16(_mm512_cmp_ps_mask(a.m, b.m, _CMP_GT_OQ), 0); }
    TANDEM_SIMD_INLINE friend vbool16 operator>=(vfloat16 a, vfloat16 b) { return vbool16(_mm512_cmp_ps_mask(a.m, b.m, _CMP_GE_OQ), 0); }
    TANDEM_SIMD_INLINE friend vbool16 operator==(vfloat16 a, vfloat16 b) { return vbool16(_mm512_cmp_ps_mask(a.m, b.m, _CMP_EQ_OQ), 0); }
};

TANDEM_SIMD_INLINE vfloat16 select(vbool16 mask, vfloat16 a, vfloat16 b) { return vfloat16(_mm512_mask_blend_ps(mask.m, b.m, a.m)); }
TANDEM_SIMD_INLINE vbool16 select(vbool16 mask, vbool16 a, vbool16 b) { return vbool16::from_bits((mask.m & a.m) | (~mask.m & b.m)); }
// Operand order as vfloat4's (_mm_min_ps(b, a)): the same lane results, NaNs included.
TANDEM_SIMD_INLINE vfloat16 vmin(vfloat16 a, vfloat16 b) { return vfloat16(_mm512_min_ps(b.m, a.m)); }
TANDEM_SIMD_INLINE vfloat16 vmax(vfloat16 a, vfloat16 b) { return vfloat16(_mm512_max_ps(b.m, a.m)); }
TANDEM_SIMD_INLINE vbool16 signbit(vfloat16 a) { return vbool16(_mm512_movepi32_mask(_mm512_castps_si512(a.m)), 0); }
TANDEM_SIMD_INLINE vfloat16 vabs(vfloat16 a) {
    return vfloat16(_mm512_castsi512_ps(_mm512_and_si512(_mm512_castps_si512(a.m), _mm512_set1_epi32(INT32_MAX))));
}
// The smallest lane (lanes are not NaN where the kernels reduce: entry distances of hit
// lanes, +inf elsewhere), by a shuffle tree rather than 15 scalar compares.
TANDEM_SIMD_INLINE float reduce_min(vfloat16 a) { return _mm512_reduce_min_ps(a.m); }

using vfloatw = vfloat16;

#elif defined(TANDEM_ISA_AVX2)

struct vbool8 {
    __m256 m;
    vbool8() = default;
    TANDEM_SIMD_INLINE explicit vbool8(__m256 v) : m(v) {}
    TANDEM_SIMD_INLINE explicit vbool8(bool b) : m(_mm256_castsi256_ps(_mm256_set1_epi32(b ? -1 : 0))) {}
    TANDEM_SIMD_INLINE static vbool8 from_bits(int bits) {
        const __m256i lanes = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
        const __m256i set = _mm256_and_si256(_mm256_set1_epi32(bits), lanes);
        return vbool8(_mm256_castsi256_ps(_mm256_cmpeq_epi32(set, lanes)));
    }
    TANDEM_SIMD_INLINE int bits() const { return _mm256_movemask_ps(m); }
    TANDEM_SIMD_INLINE bool any() const { return bits() != 0; }
    TANDEM_SIMD_INLINE bool all() const { return bits() == 0xFF; }
    TANDEM_SIMD_INLINE bool none() const { return bits() == 0; }
    TANDEM_SIMD_INLINE bool operator[](int i) const { return (bits() >> i) & 1; }
    TANDEM_SIMD_INLINE friend vbool8 operator&(vbool8 a, vbool8 b) { return vbool8(_mm256_and_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vbool8 operator|(vbool8 a, vbool8 b) { return vbool8(_mm256_or_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vbool8 operator^(vbool8 a, vbool8 b) { return vbool8(_mm256_xor_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vbool8 andnot(vbool8 a, vbool8 b) { return vbool8(_mm256_andnot_ps(b.m, a.m)); }  // a & ~b
};

struct vfloat8 {
    using Mask = vbool8;
    static constexpr int kWidth = 8;
    __m256 m;
    vfloat8() = default;
    TANDEM_SIMD_INLINE explicit vfloat8(__m256 v) : m(v) {}
    TANDEM_SIMD_INLINE vfloat8(float s) : m(_mm256_set1_ps(s)) {}  // NOLINT: broadcast
    TANDEM_SIMD_INLINE static vfloat8 load(const float* p) { return vfloat8(_mm256_loadu_ps(p)); }
    // Lanes 4k..4k+3 from parts[k] (as vfloat16::join).
    TANDEM_SIMD_INLINE static vfloat8 join(const vfloat4 (&parts)[2]) { return vfloat8(_mm256_set_m128(parts[1].m, parts[0].m)); }
    TANDEM_SIMD_INLINE void store(float* p) const { _mm256_storeu_ps(p, m); }
    TANDEM_SIMD_INLINE float operator[](int i) const {
        alignas(32) float v[8];
        _mm256_store_ps(v, m);
        return v[i];
    }
    TANDEM_SIMD_INLINE friend vfloat8 operator+(vfloat8 a, vfloat8 b) { return vfloat8(_mm256_add_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vfloat8 operator-(vfloat8 a, vfloat8 b) { return vfloat8(_mm256_sub_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vfloat8 operator*(vfloat8 a, vfloat8 b) { return vfloat8(_mm256_mul_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vfloat8 operator/(vfloat8 a, vfloat8 b) { return vfloat8(_mm256_div_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vfloat8 operator-(vfloat8 a) { return vfloat8(_mm256_xor_ps(a.m, _mm256_set1_ps(-0.0f))); }
    TANDEM_SIMD_INLINE friend vbool8 operator<(vfloat8 a, vfloat8 b) { return vbool8(_mm256_cmp_ps(a.m, b.m, _CMP_LT_OQ)); }
    TANDEM_SIMD_INLINE friend vbool8 operator<=(vfloat8 a, vfloat8 b) { return vbool8(_mm256_cmp_ps(a.m, b.m, _CMP_LE_OQ)); }
    TANDEM_SIMD_INLINE friend vbool8 operator>(vfloat8 a, vfloat8 b) { return vbool8(_mm256_cmp_ps(a.m, b.m, _CMP_GT_OQ)); }
    TANDEM_SIMD_INLINE friend vbool8 operator>=(vfloat8 a, vfloat8 b) { return vbool8(_mm256_cmp_ps(a.m, b.m, _CMP_GE_OQ)); }
    TANDEM_SIMD_INLINE friend vbool8 operator==(vfloat8 a, vfloat8 b) { return vbool8(_mm256_cmp_ps(a.m, b.m, _CMP_EQ_OQ)); }
};

TANDEM_SIMD_INLINE vfloat8 select(vbool8 mask, vfloat8 a, vfloat8 b) { return vfloat8(_mm256_blendv_ps(b.m, a.m, mask.m)); }
TANDEM_SIMD_INLINE vbool8 select(vbool8 mask, vbool8 a, vbool8 b) { return vbool8(_mm256_blendv_ps(b.m, a.m, mask.m)); }
TANDEM_SIMD_INLINE vfloat8 vmin(vfloat8 a, vfloat8 b) { return vfloat8(_mm256_min_ps(b.m, a.m)); }
TANDEM_SIMD_INLINE vfloat8 vmax(vfloat8 a, vfloat8 b) { return vfloat8(_mm256_max_ps(b.m, a.m)); }
TANDEM_SIMD_INLINE vbool8 signbit(vfloat8 a) { return vbool8(_mm256_castsi256_ps(_mm256_srai_epi32(_mm256_castps_si256(a.m), 31))); }
TANDEM_SIMD_INLINE vfloat8 vabs(vfloat8 a) { return vfloat8(_mm256_andnot_ps(_mm256_set1_ps(-0.0f), a.m)); }
// The smallest lane (not NaN where the kernels reduce), by halving twice.
TANDEM_SIMD_INLINE float reduce_min(vfloat8 a) {
    const __m128 half = _mm_min_ps(_mm256_castps256_ps128(a.m), _mm256_extractf128_ps(a.m, 1));
    const __m128 quarter = _mm_min_ps(half, _mm_movehl_ps(half, half));
    return _mm_cvtss_f32(_mm_min_ss(quarter, _mm_shuffle_ps(quarter, quarter, 1)));
}

using vfloatw = vfloat8;

#else

using vfloatw = vfloat4;

#endif

TANDEM_ISA_END
}  // namespace tandem
