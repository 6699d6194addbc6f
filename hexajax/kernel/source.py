"""The whole C++ translation unit of a fused scan: helpers, the per-chunk loop, the entry point.

Entry point ``hj_kernel(n, K, in, out, threads)``, called by the XLA FFI handler ``hj_ffi``:
``n`` members, ``K`` steps; ``in`` points at the step's constants, the carry and the K steps of
inputs, ``out`` at the new carry and the K steps of outputs, every buffer member-major (member
m's K·size values contiguous). Members run ``LANES`` at a time in GCC vectors; the tail chunk
repeats its last member in the spare lanes and stores only the real ones. Chunks are split
over ``threads`` threads.
"""

from __future__ import annotations

import math

from hexajax.kernel.codegen import Translator
from hexajax.kernel.values import C_TYPE, LANES, MEM_TYPE, Val, kind_of

PRELUDE = r"""
#include <algorithm>
#include "xla/ffi/api/ffi.h"
#include <cmath>
#include <cstdint>
#include <thread>
#include <vector>

#define W LANES_VALUE
typedef float vf __attribute__((vector_size(4 * W)));
typedef int32_t vi __attribute__((vector_size(4 * W)));

static inline vf bf(float x) { return (vf){} + x; }
static inline vi bi(int32_t x) { return (vi){} + x; }

#define LANEWISE1(name, f) \
  static inline vf name(vf a) { vf r; for (int l = 0; l < W; l++) r[l] = f(a[l]); return r; }
#define LANEWISE2(name, f) \
  static inline vf name(vf a, vf b) { \
    vf r; for (int l = 0; l < W; l++) r[l] = f(a[l], b[l]); return r; }
#if defined(__AVX2__) && defined(HJ_MVEC) && W % 8 == 0
// glibc's vector math (libmvec): eight lanes per call.
#include <cstring>
#include <immintrin.h>
extern "C" {
__m256 _ZGVdN8v_expf(__m256); __m256 _ZGVdN8v_logf(__m256); __m256 _ZGVdN8v_sinf(__m256);
__m256 _ZGVdN8v_cosf(__m256); __m256 _ZGVdN8v_asinf(__m256); __m256 _ZGVdN8v_acosf(__m256);
__m256 _ZGVdN8v_atanf(__m256); __m256 _ZGVdN8v_tanhf(__m256);
__m256 _ZGVdN8vv_atan2f(__m256, __m256); __m256 _ZGVdN8vv_powf(__m256, __m256);
}
#define VECTOR1(name, f) \
  static inline vf name(vf a) { \
    vf r; for (int h = 0; h < W; h += 8) { __m256 x; std::memcpy(&x, (float*)&a + h, 32); \
      x = f(x); std::memcpy((float*)&r + h, &x, 32); } return r; }
#define VECTOR2(name, f) \
  static inline vf name(vf a, vf b) { \
    vf r; for (int h = 0; h < W; h += 8) { __m256 x, y; std::memcpy(&x, (float*)&a + h, 32); \
      std::memcpy(&y, (float*)&b + h, 32); x = f(x, y); std::memcpy((float*)&r + h, &x, 32); } \
    return r; }
VECTOR1(v_exp, _ZGVdN8v_expf) VECTOR1(v_log, _ZGVdN8v_logf) VECTOR1(v_sin, _ZGVdN8v_sinf)
VECTOR1(v_cos, _ZGVdN8v_cosf) VECTOR1(v_asin, _ZGVdN8v_asinf) VECTOR1(v_acos, _ZGVdN8v_acosf)
VECTOR1(v_atan, _ZGVdN8v_atanf) VECTOR1(v_tanh, _ZGVdN8v_tanhf)
VECTOR2(v_atan2, _ZGVdN8vv_atan2f) VECTOR2(v_pow, _ZGVdN8vv_powf)
VECTOR1(v_sqrt, _mm256_sqrt_ps)
#else
LANEWISE1(v_exp, expf) LANEWISE1(v_log, logf) LANEWISE1(v_sin, sinf) LANEWISE1(v_cos, cosf)
LANEWISE1(v_asin, asinf) LANEWISE1(v_acos, acosf) LANEWISE1(v_atan, atanf)
LANEWISE1(v_tanh, tanhf) LANEWISE2(v_atan2, atan2f) LANEWISE2(v_pow, powf)
LANEWISE1(v_sqrt, __builtin_sqrtf)
#endif
LANEWISE1(v_tan, tanf) LANEWISE1(v_log1p, log1pf) LANEWISE1(v_expm1, expm1f)
LANEWISE1(v_exp2, exp2f) LANEWISE1(v_cbrt, cbrtf) LANEWISE1(v_floor, floorf)
LANEWISE1(v_ceil, ceilf) LANEWISE1(v_erf, erff) LANEWISE1(v_round, roundf)
LANEWISE1(v_rint, rintf) LANEWISE2(v_fmod, fmodf) LANEWISE2(v_nextafter, nextafterf)

static inline vf v_abs(vf a) { return (vf)((vi)a & bi(0x7fffffff)); }
static inline vf v_sign(vf a) { return a > bf(0.0f) ? bf(1.0f) : (a < bf(0.0f) ? bf(-1.0f) : a); }
// XLA's max and min propagate NaN.
static inline vf v_max(vf a, vf b) { return ((a > b) | (a != a)) ? a : b; }
static inline vf v_min(vf a, vf b) { return ((a < b) | (a != a)) ? a : b; }
static inline vf v_logistic(vf a) { return bf(1.0f) / (bf(1.0f) + v_exp(-a)); }
static inline vf v_rsqrt(vf a) { return bf(1.0f) / v_sqrt(a); }
static inline vi vi_max(vi a, vi b) { return a > b ? a : b; }
static inline vi vi_min(vi a, vi b) { return a < b ? a : b; }
static inline vi vi_abs(vi a) { return a < bi(0) ? -a : a; }
static inline vi vi_sign(vi a) { return a > bi(0) ? bi(1) : (a < bi(0) ? bi(-1) : bi(0)); }
// XLA's float-to-int conversion: NaN to 0, saturating at the int32 range.
static inline vi v_to_int(vf a) {
  vf c = v_min(v_max(a, bf(-2147483648.0f)), bf(2147483520.0f));
  return __builtin_convertvector((a != a) ? bf(0.0f) : c, vi);
}

// Lane l holds member mem[l]; stores skip the lanes past the last member.
template <typename V, typename T>
static inline V ld(const T* p, int64_t stride, const int64_t* mem, int64_t off) {
  V r;
  for (int l = 0; l < W; l++) r[l] = p[mem[l] * stride + off];
  return r;
}
template <typename T, typename V>
static inline void st(T* p, int64_t stride, const int64_t* mem, int valid, int64_t off, V v) {
  for (int l = 0; l < valid; l++) p[mem[l] * stride + off] = v[l];
}
#define ld_f(...) ld<vf>(__VA_ARGS__)
#define ld_i(...) ld<vi>(__VA_ARGS__)
#define ld_b(...) (-ld<vi>(__VA_ARGS__))
#define st_f st
#define st_i st
#define st_b(p, stride, mem, valid, off, v) st(p, stride, mem, valid, off, (v) & bi(1))
"""

ENTRY = r"""
static void hj_kernel(int64_t n, int64_t K, void** in, void** out, int64_t threads) {
  int64_t chunks = (n + W - 1) / W;
  threads = std::max<int64_t>(1, std::min(threads, chunks));
  auto work = [&](int64_t t) {
    for (int64_t c = t; c < chunks; c += threads) run_chunk(c * W, n, K, in, out);
  };
  std::vector<std::thread> pool;
  for (int64_t t = 1; t < threads; t++) pool.emplace_back(work, t);
  work(0);
  for (auto& th : pool) th.join();
}

// The XLA FFI handler: buffers in the order of the jaxpr's constvars, carry and inputs; the
// member count from the first carry buffer (REF_SIZE values a member).
static xla::ffi::Error hj_ffi_impl(int64_t threads, int64_t steps, xla::ffi::RemainingArgs args,
                                   xla::ffi::RemainingRets rets) {
  void* in[N_IN + 1];
  void* out[N_OUT + 1];
  for (size_t i = 0; i < N_IN; i++) {
    auto b = args.get<xla::ffi::AnyBuffer>(i);
    if (b.has_error()) return b.error();
    in[i] = b.value().untyped_data();
  }
  for (size_t i = 0; i < N_OUT; i++) {
    auto r = rets.get<xla::ffi::AnyBuffer>(i);
    if (r.has_error()) return r.error();
    out[i] = r.value()->untyped_data();
  }
  int64_t n = (int64_t)args.get<xla::ffi::AnyBuffer>(REF).value().element_count() / REF_SIZE;
  if (n > 0) hj_kernel(n, steps, in, out, threads);
  return xla::ffi::Error::Success();
}

XLA_FFI_DEFINE_HANDLER_SYMBOL(hj_ffi, hj_ffi_impl,
                              xla::ffi::Ffi::Bind()
                                  .Attr<int64_t>("threads")
                                  .Attr<int64_t>("steps")
                                  .RemainingArgs()
                                  .RemainingRets());
"""


def _size(aval) -> int:
    return math.prod(aval.shape)


def kernel_source(closed_jaxpr, n_carry: int) -> str:
    """The translation unit for the scan body ``closed_jaxpr``: constvars are the per-member
    constants, invars the carry (first ``n_carry``) then one step's inputs; outvars the carry
    then one step's outputs. Raises ``Unsupported`` naming what it cannot translate."""
    jaxpr = closed_jaxpr.jaxpr
    const_avals = [v.aval for v in jaxpr.constvars]
    carry_avals = [v.aval for v in jaxpr.invars[:n_carry]]
    x_avals = [v.aval for v in jaxpr.invars[n_carry:]]
    y_avals = [v.aval for v in jaxpr.outvars[n_carry:]]
    pre: list[str] = []
    loop: list[str] = []
    post: list[str] = []
    slot = 0

    def inputs(avals, prefix, per_step, into, mutable=False):
        nonlocal slot
        values = []
        for i, aval in enumerate(avals):
            kind, size = kind_of(aval.dtype), _size(aval)
            ptr = f"p_{prefix}{i}"
            pre.append(f"const {MEM_TYPE[kind]}* {ptr} = (const {MEM_TYPE[kind]}*)in[{slot}];")
            slot += 1
            stride = f"K * {size}" if per_step else str(size)
            names = []
            for e in range(size):
                off = f"k * {size} + {e}" if per_step else str(e)
                name = f"{prefix}{i}_{e}"
                qualifier = "" if mutable else "const "
                into.append(
                    f"{qualifier}{C_TYPE[kind]} {name} = ld_{kind}({ptr}, {stride}, mem, {off});"
                )
                names.append(name)
            values.append(Val(kind, aval.shape, names))
        return values

    consts = inputs(const_avals, "a", False, pre)
    carry = inputs(carry_avals, "c", False, pre, mutable=True)
    xs = inputs(x_avals, "x", True, loop)

    translator = Translator()
    outs = translator.run(jaxpr, consts, carry + xs)
    loop += translator.out.lines

    out_slot = 0
    assigns = []
    for i, (aval, value) in enumerate(zip(carry_avals, outs[:n_carry])):
        kind = kind_of(aval.dtype)
        ptr = f"q_c{i}"
        pre.append(f"{MEM_TYPE[kind]}* {ptr} = ({MEM_TYPE[kind]}*)out[{out_slot}];")
        out_slot += 1
        for e, expr in enumerate(value.elems):
            loop.append(f"const {C_TYPE[kind]} n{i}_{e} = {expr};")
            assigns.append(f"c{i}_{e} = n{i}_{e};")
            post.append(f"st_{kind}({ptr}, {_size(aval)}, mem, valid, {e}, c{i}_{e});")
    for i, (aval, value) in enumerate(zip(y_avals, outs[n_carry:])):
        kind, size = kind_of(aval.dtype), _size(aval)
        ptr = f"q_y{i}"
        pre.append(f"{MEM_TYPE[kind]}* {ptr} = ({MEM_TYPE[kind]}*)out[{out_slot}];")
        out_slot += 1
        for e, expr in enumerate(value.elems):
            loop.append(f"st_{kind}({ptr}, K * {size}, mem, valid, k * {size} + {e}, {expr});")
    loop += assigns

    body = "\n".join(
        [
            "static void run_chunk(int64_t m0, int64_t n, int64_t K, void** in, void** out) {",
            "int64_t mem[W];",
            "for (int l = 0; l < W; l++) mem[l] = std::min<int64_t>(m0 + l, n - 1);",
            "const int valid = (int)std::min<int64_t>(W, n - m0);",
            *pre,
            "for (int64_t k = 0; k < K; k++) {",
            *loop,
            "}",
            *post,
            "}",
        ]
    )
    entry = (
        ENTRY.replace("N_IN", str(slot))
        .replace("N_OUT", str(out_slot))
        .replace("REF_SIZE", str(_size(carry_avals[0])))
        .replace("REF", str(len(const_avals)))
    )
    return PRELUDE.replace("LANES_VALUE", str(LANES)) + body + entry
