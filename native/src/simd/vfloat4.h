// 4-wide SIMD values: the one place in Tandem that uses intrinsics. Kernels are written
// against vfloat4 / vbool4 only, so wider variants (and other ISAs) slot in here.
//
// Every operation is the plain IEEE single-precision operation per lane (no fused
// multiply-add, no approximate reciprocals): a lane computes bit for bit what the scalar
// code computes for the same ray, which is how packet and bundle answers equal single-ray
// answers exactly.
#pragma once

#include "../core/float_bounds.h"
#include "../core/vec.h"
#include "isa.h"

#include <cstdint>

// One-instruction wrappers are always inlined: the kernels are written in them, and a
// call per lane operation would cost more than the operation (GCC left some broadcasts as
// calls in the AVX2 kernels, which made them slower than the SSE4.2 ones).
#if defined(__GNUC__) || defined(__clang__)
#define TANDEM_SIMD_INLINE [[gnu::always_inline]] inline
#else
#define TANDEM_SIMD_INLINE inline
#endif

#if defined(__SSE4_1__)
#include <smmintrin.h>
#define TANDEM_SIMD_SSE 1
#else
#include <algorithm>
#include <cmath>
#define TANDEM_SIMD_SSE 0
#endif

namespace tandem {
TANDEM_ISA_BEGIN

// The scalar and Vec3f overloads of the names below live in tandem:: (shared with the
// rest of the module); these make them visible beside the vfloat4 ones declared here,
// which would otherwise hide them inside the kernels' namespace.
using tandem::vabs;
using tandem::vmax;
using tandem::vmin;
using tandem::widen_far;

constexpr int kPacketWidth = 4;

#if TANDEM_SIMD_SSE

struct vbool4 {
    __m128 m;
    vbool4() = default;
    TANDEM_SIMD_INLINE explicit vbool4(__m128 v) : m(v) {}
    TANDEM_SIMD_INLINE explicit vbool4(bool b) : m(_mm_castsi128_ps(_mm_set1_epi32(b ? -1 : 0))) {}
    TANDEM_SIMD_INLINE static vbool4 from_bits(int bits) {
        const __m128i lanes = _mm_set_epi32(8, 4, 2, 1);
        const __m128i set = _mm_and_si128(_mm_set1_epi32(bits), lanes);
        return vbool4(_mm_castsi128_ps(_mm_cmpeq_epi32(set, lanes)));
    }
    TANDEM_SIMD_INLINE int bits() const { return _mm_movemask_ps(m); }
    TANDEM_SIMD_INLINE bool any() const { return bits() != 0; }
    TANDEM_SIMD_INLINE bool all() const { return bits() == 0xF; }
    TANDEM_SIMD_INLINE bool none() const { return bits() == 0; }
    TANDEM_SIMD_INLINE bool operator[](int i) const { return (bits() >> i) & 1; }
    TANDEM_SIMD_INLINE friend vbool4 operator&(vbool4 a, vbool4 b) { return vbool4(_mm_and_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vbool4 operator|(vbool4 a, vbool4 b) { return vbool4(_mm_or_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vbool4 operator^(vbool4 a, vbool4 b) { return vbool4(_mm_xor_ps(a.m, b.m)); }
    // a & ~b
    TANDEM_SIMD_INLINE friend vbool4 andnot(vbool4 a, vbool4 b) { return vbool4(_mm_andnot_ps(b.m, a.m)); }
};

struct vfloat4 {
    using Mask = vbool4;
    static constexpr int kWidth = 4;
    __m128 m;
    vfloat4() = default;
    TANDEM_SIMD_INLINE explicit vfloat4(__m128 v) : m(v) {}
    TANDEM_SIMD_INLINE vfloat4(float s) : m(_mm_set1_ps(s)) {}  // NOLINT: broadcast is the natural conversion
    TANDEM_SIMD_INLINE vfloat4(float a, float b, float c, float d) : m(_mm_setr_ps(a, b, c, d)) {}
    TANDEM_SIMD_INLINE static vfloat4 load(const float* p) { return vfloat4(_mm_loadu_ps(p)); }
    // (p[0], p[1], p[2], 0), reading exactly three floats (a Vec3f at the end of its array).
    TANDEM_SIMD_INLINE static vfloat4 load3(const float* p) {
        const __m128 xy = _mm_castsi128_ps(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(p)));
        return vfloat4(_mm_movelh_ps(xy, _mm_load_ss(p + 2)));
    }
    TANDEM_SIMD_INLINE void store(float* p) const { _mm_storeu_ps(p, m); }
    TANDEM_SIMD_INLINE float operator[](int i) const {
        alignas(16) float v[4];
        _mm_store_ps(v, m);
        return v[i];
    }

    TANDEM_SIMD_INLINE friend vfloat4 operator+(vfloat4 a, vfloat4 b) { return vfloat4(_mm_add_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vfloat4 operator-(vfloat4 a, vfloat4 b) { return vfloat4(_mm_sub_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vfloat4 operator*(vfloat4 a, vfloat4 b) { return vfloat4(_mm_mul_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vfloat4 operator/(vfloat4 a, vfloat4 b) { return vfloat4(_mm_div_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vfloat4 operator-(vfloat4 a) { return vfloat4(_mm_xor_ps(a.m, _mm_set1_ps(-0.0f))); }
    TANDEM_SIMD_INLINE friend vbool4 operator<(vfloat4 a, vfloat4 b) { return vbool4(_mm_cmplt_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vbool4 operator<=(vfloat4 a, vfloat4 b) { return vbool4(_mm_cmple_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vbool4 operator>(vfloat4 a, vfloat4 b) { return vbool4(_mm_cmpgt_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vbool4 operator>=(vfloat4 a, vfloat4 b) { return vbool4(_mm_cmpge_ps(a.m, b.m)); }
    TANDEM_SIMD_INLINE friend vbool4 operator==(vfloat4 a, vfloat4 b) { return vbool4(_mm_cmpeq_ps(a.m, b.m)); }
};

// mask ? a : b per lane
TANDEM_SIMD_INLINE vfloat4 select(vbool4 mask, vfloat4 a, vfloat4 b) { return vfloat4(_mm_blendv_ps(b.m, a.m, mask.m)); }
// b < a ? b : a and b > a ? b : a per lane, as std::min(a, b) and std::max(a, b): a NaN
// in either operand yields a, and of two equal values (+0 and -0) a is kept. The traversals
// rely on it: vmin(t1, limit) keeps t1 when the limit is NaN.
TANDEM_SIMD_INLINE vfloat4 vmin(vfloat4 a, vfloat4 b) { return vfloat4(_mm_min_ps(b.m, a.m)); }
TANDEM_SIMD_INLINE vfloat4 vmax(vfloat4 a, vfloat4 b) { return vfloat4(_mm_max_ps(b.m, a.m)); }
TANDEM_SIMD_INLINE vbool4 select(vbool4 mask, vbool4 a, vbool4 b) { return vbool4(_mm_blendv_ps(b.m, a.m, mask.m)); }
TANDEM_SIMD_INLINE vbool4 signbit(vfloat4 a) { return vbool4(_mm_castsi128_ps(_mm_srai_epi32(_mm_castps_si128(a.m), 31))); }
TANDEM_SIMD_INLINE vfloat4 vabs(vfloat4 a) { return vfloat4(_mm_andnot_ps(_mm_set1_ps(-0.0f), a.m)); }
// Rows to columns: afterwards a holds the old first lanes of a, b, c, d, and so on.
TANDEM_SIMD_INLINE void transpose(vfloat4& a, vfloat4& b, vfloat4& c, vfloat4& d) {
    _MM_TRANSPOSE4_PS(a.m, b.m, c.m, d.m);
}
// Lanes 0-2 of a, lane 3 zero (for 3-vectors whose fourth lane carries other data).
TANDEM_SIMD_INLINE vfloat4 clear_lane3(vfloat4 a) { return vfloat4(_mm_blend_ps(a.m, _mm_setzero_ps(), 0x8)); }
// The xyz lanes of three vectors transposed: x = (a0, b0, c0, 0), y = (a1, b1, c1, 0),
// z = (a2, b2, c2, 0).
TANDEM_SIMD_INLINE void transpose3(vfloat4 a, vfloat4 b, vfloat4 c, vfloat4& x, vfloat4& y, vfloat4& z) {
    const __m128 ab_low = _mm_unpacklo_ps(a.m, b.m);   // a0 b0 a1 b1
    const __m128 ab_high = _mm_unpackhi_ps(a.m, b.m);  // a2 b2 a3 b3
    const __m128 c_low = _mm_unpacklo_ps(c.m, _mm_setzero_ps());   // c0 0 c1 0
    const __m128 c_high = _mm_unpackhi_ps(c.m, _mm_setzero_ps());  // c2 0 c3 0
    x = vfloat4(_mm_movelh_ps(ab_low, c_low));
    y = vfloat4(_mm_movehl_ps(c_low, ab_low));
    z = vfloat4(_mm_movelh_ps(ab_high, c_high));
}
// Each lane rounded toward zero (to an integer-valued float).
TANDEM_SIMD_INLINE vfloat4 truncate(vfloat4 a) { return vfloat4(_mm_round_ps(a.m, _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC)); }
// Each lane converted to int32 toward zero; lanes must lie within the int32 range.
TANDEM_SIMD_INLINE void store_truncated(vfloat4 a, std::int32_t* out) {
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out), _mm_cvttps_epi32(a.m));
}

// a > low ? a : low per lane: unlike vmax(a, low), a NaN in `a` yields low (a clamp that
// must end in range whatever comes in).
TANDEM_SIMD_INLINE vfloat4 max_or_low(vfloat4 a, vfloat4 low) { return vfloat4(_mm_max_ps(a.m, low.m)); }

// Each lane converted to int32 toward zero and multiplied by 2^kShift; the products must
// lie within the int32 range.
template <int kShift>
TANDEM_SIMD_INLINE void store_truncated_shifted(vfloat4 a, std::int32_t* out) {
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out), _mm_slli_epi32(_mm_cvttps_epi32(a.m), kShift));
}

#else  // portable fallback: plain per-lane arithmetic with the same semantics

struct vbool4 {
    std::uint32_t lanes = 0;  // bit i set = lane i true
    vbool4() = default;
    explicit vbool4(bool b) : lanes(b ? 0xFu : 0u) {}
    static vbool4 from_bits(int bits) {
        vbool4 r;
        r.lanes = static_cast<std::uint32_t>(bits) & 0xFu;
        return r;
    }
    int bits() const { return static_cast<int>(lanes); }
    bool any() const { return lanes != 0; }
    bool all() const { return lanes == 0xF; }
    bool none() const { return lanes == 0; }
    bool operator[](int i) const { return (lanes >> i) & 1u; }
    friend vbool4 operator&(vbool4 a, vbool4 b) { return from_bits(static_cast<int>(a.lanes & b.lanes)); }
    friend vbool4 operator|(vbool4 a, vbool4 b) { return from_bits(static_cast<int>(a.lanes | b.lanes)); }
    friend vbool4 operator^(vbool4 a, vbool4 b) { return from_bits(static_cast<int>(a.lanes ^ b.lanes)); }
    friend vbool4 andnot(vbool4 a, vbool4 b) { return from_bits(static_cast<int>(a.lanes & ~b.lanes)); }
};

struct vfloat4 {
    using Mask = vbool4;
    static constexpr int kWidth = 4;
    float v[4];
    vfloat4() = default;
    vfloat4(float s) : v{s, s, s, s} {}  // NOLINT
    vfloat4(float a, float b, float c, float d) : v{a, b, c, d} {}
    static vfloat4 load(const float* p) { return {p[0], p[1], p[2], p[3]}; }
    static vfloat4 load3(const float* p) { return {p[0], p[1], p[2], 0.0f}; }
    void store(float* p) const {
        for (int i = 0; i < 4; ++i) p[i] = v[i];
    }
    float operator[](int i) const { return v[i]; }

    template <class Op>
    static vfloat4 map(vfloat4 a, vfloat4 b, Op op) {
        return {op(a.v[0], b.v[0]), op(a.v[1], b.v[1]), op(a.v[2], b.v[2]), op(a.v[3], b.v[3])};
    }
    template <class Op>
    static vbool4 test(vfloat4 a, vfloat4 b, Op op) {
        int bits = 0;
        for (int i = 0; i < 4; ++i) bits |= op(a.v[i], b.v[i]) ? (1 << i) : 0;
        return vbool4::from_bits(bits);
    }
    friend vfloat4 operator+(vfloat4 a, vfloat4 b) { return map(a, b, [](float x, float y) { return x + y; }); }
    friend vfloat4 operator-(vfloat4 a, vfloat4 b) { return map(a, b, [](float x, float y) { return x - y; }); }
    friend vfloat4 operator*(vfloat4 a, vfloat4 b) { return map(a, b, [](float x, float y) { return x * y; }); }
    friend vfloat4 operator/(vfloat4 a, vfloat4 b) { return map(a, b, [](float x, float y) { return x / y; }); }
    friend vfloat4 operator-(vfloat4 a) { return {-a.v[0], -a.v[1], -a.v[2], -a.v[3]}; }
    friend vbool4 operator<(vfloat4 a, vfloat4 b) { return test(a, b, [](float x, float y) { return x < y; }); }
    friend vbool4 operator<=(vfloat4 a, vfloat4 b) { return test(a, b, [](float x, float y) { return x <= y; }); }
    friend vbool4 operator>(vfloat4 a, vfloat4 b) { return test(a, b, [](float x, float y) { return x > y; }); }
    friend vbool4 operator>=(vfloat4 a, vfloat4 b) { return test(a, b, [](float x, float y) { return x >= y; }); }
    friend vbool4 operator==(vfloat4 a, vfloat4 b) { return test(a, b, [](float x, float y) { return x == y; }); }
};

inline vfloat4 select(vbool4 mask, vfloat4 a, vfloat4 b) {
    return {mask[0] ? a.v[0] : b.v[0], mask[1] ? a.v[1] : b.v[1], mask[2] ? a.v[2] : b.v[2],
            mask[3] ? a.v[3] : b.v[3]};
}
inline vbool4 select(vbool4 mask, vbool4 a, vbool4 b) {
    return vbool4::from_bits((mask.bits() & a.bits()) | (~mask.bits() & b.bits()));
}
inline vfloat4 vmin(vfloat4 a, vfloat4 b) { return select(b < a, b, a); }  // SSE's minps(b, a)
inline vfloat4 vmax(vfloat4 a, vfloat4 b) { return select(b > a, b, a); }
inline vbool4 signbit(vfloat4 a) {
    int bits = 0;
    for (int i = 0; i < 4; ++i) bits |= std::signbit(a.v[i]) ? (1 << i) : 0;
    return vbool4::from_bits(bits);
}
inline vfloat4 vabs(vfloat4 a) { return {std::fabs(a.v[0]), std::fabs(a.v[1]), std::fabs(a.v[2]), std::fabs(a.v[3])}; }
inline void transpose(vfloat4& a, vfloat4& b, vfloat4& c, vfloat4& d) {
    const vfloat4 r[4] = {a, b, c, d};
    vfloat4* out[4] = {&a, &b, &c, &d};
    for (int i = 0; i < 4; ++i) *out[i] = {r[0].v[i], r[1].v[i], r[2].v[i], r[3].v[i]};
}
inline vfloat4 clear_lane3(vfloat4 a) { return {a.v[0], a.v[1], a.v[2], 0.0f}; }
inline void transpose3(vfloat4 a, vfloat4 b, vfloat4 c, vfloat4& x, vfloat4& y, vfloat4& z) {
    x = {a.v[0], b.v[0], c.v[0], 0.0f};
    y = {a.v[1], b.v[1], c.v[1], 0.0f};
    z = {a.v[2], b.v[2], c.v[2], 0.0f};
}
inline vfloat4 truncate(vfloat4 a) { return {std::trunc(a.v[0]), std::trunc(a.v[1]), std::trunc(a.v[2]), std::trunc(a.v[3])}; }
inline void store_truncated(vfloat4 a, std::int32_t* out) {
    for (int i = 0; i < 4; ++i) out[i] = static_cast<std::int32_t>(a.v[i]);
}

inline vfloat4 max_or_low(vfloat4 a, vfloat4 low) { return select(a > low, a, low); }

template <int kShift>
void store_truncated_shifted(vfloat4 a, std::int32_t* out) {
    for (int i = 0; i < 4; ++i) out[i] = static_cast<std::int32_t>(a.v[i]) * (std::int32_t{1} << kShift);
}

#endif

// Horizontal reductions: the smallest or largest lane where no lane is NaN; a NaN lane can
// hide another lane's value or come out itself: callers where that matters keep NaNs out.
TANDEM_SIMD_INLINE float reduce_min(vfloat4 a) {
    const vfloat4 pairs = vmin(a, vfloat4(a[2], a[3], a[0], a[1]));
    return pairs[0] < pairs[1] ? pairs[0] : pairs[1];
}
TANDEM_SIMD_INLINE float reduce_max(vfloat4 a) {
    const vfloat4 pairs = vmax(a, vfloat4(a[2], a[3], a[0], a[1]));
    return pairs[0] > pairs[1] ? pairs[0] : pairs[1];
}
// Index of the lowest set lane; the mask must not be empty.
TANDEM_SIMD_INLINE int first_lane(int bits) { return __builtin_ctz(static_cast<unsigned>(bits)); }

TANDEM_ISA_END
}  // namespace tandem
