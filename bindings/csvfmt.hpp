// The estimate CSV formatter of piezo_uio._core (included by log_kernels.cpp), in its own file so that
// it can change without touching the bindings.
#pragma once

#include <algorithm>
#include <cfloat>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>

// ------------------------------------------------------------------------------------------------
// Estimate CSV formatting (the text of piezo_uio.logs.writers.format_csv_block, without numpy / pyarrow):
// each value rounded as round_significant(x, digits) does (same floating-point operations), then
// written in its shortest round-trip form in pyarrow's layout: fixed notation for decimal exponents
// -6..9, else d.ddde+XX / d.ddde-X; "nan", "inf", "-inf"; "-0" for negative zero.
//
// rounded() has one fast path, taken by nearly every value of an estimate (normal, not within 1e-13 of a
// power of ten, fixed notation, the rounded integer of exactly `digits` digits): no loop, no call, and with
// SIMD no branch on the digits or the layout; everything else goes through rounded_slow(), the
// straightforward version.

// The fast path's digits and layout: with AVX-512 IFMA (and VBMI, VL, BW), with AVX2, or portable (SWAR in
// 64-bit words). -march=native picks the first the machine has; CSVFMT_NO_SIMD forces the portable one.
#if !defined(CSVFMT_NO_SIMD) && defined(__AVX512IFMA__) && defined(__AVX512VBMI__) && defined(__AVX512VL__) && \
    defined(__AVX512BW__)
#define CSVFMT_SIMD 2
#elif !defined(CSVFMT_NO_SIMD) && defined(__AVX2__)
#define CSVFMT_SIMD 1
#else
#define CSVFMT_SIMD 0
#endif
#if CSVFMT_SIMD
#include <immintrin.h>
#elif defined(__SSE2__) && !defined(CSVFMT_NO_SIMD)
#include <emmintrin.h>
#endif

namespace csvfmt {

#if defined(__GNUC__) || defined(__clang__)
#define CSVFMT_NOINLINE __attribute__((noinline))
#else
#define CSVFMT_NOINLINE
#endif

inline std::uint64_t bits_of(double v) {
  std::uint64_t b;
  std::memcpy(&b, &v, sizeof b);
  return b;
}

struct Tables {
  double p[309];    // the double nearest 10^k (as float("1e<k>")): exact for k <= 22
  double neg[309];  // the double nearest 10^-k (as float("1e-<k>"))
  // floor(log10(ax)) by binade (the biased exponent field of ax, normal ax), on the bits of ax (for
  // positive doubles the order of the bits is the order of the values): e = e0 + (bits >= thr), except in
  // the 1e-13 band around the one power of ten (if any) near the binade, lo < ax < hi, which is
  // bits - (bits(lo) + 1) < bits(hi) - bits(lo) - 1 = band_w (unsigned; band_w = 0 if there is none),
  // where libm's log10 decides as in numpy.
  struct Binade {
    std::uint64_t thr, band_lo;
    std::uint32_t band_w;
    std::int32_t e0;
  };
  Binade bin[2048];

  Tables() {
    for (int k = 0; k < 309; ++k) {
      p[k] = std::strtod(("1e" + std::to_string(k)).c_str(), nullptr);
      neg[k] = std::strtod(("1e-" + std::to_string(k)).c_str(), nullptr);
    }
    auto pk = [this](int k) { return k >= 0 ? p[k] : neg[-k]; };
    for (int E = 0; E < 2048; ++E) {
      Binade& B = bin[E];
      B = {~std::uint64_t{0}, 0, 0, 0};
      if (E == 0 || E == 2047) continue;  // subnormals and zero, inf and nan: not looked up
      const double lo2 = std::ldexp(1.0, E - 1023), hi2 = 2 * lo2;  // the binade [lo2, hi2)
      // e0: the largest k with 10^k <= lo2, so that 10^e0 <= ax < 10^(e0 + 2) in the binade
      int e0 = std::max(-308, static_cast<int>(std::floor((E - 1023) * 0.30103)) - 2);  // (a few below)
      while (e0 < 308 && pk(e0 + 1) <= lo2) ++e0;
      B.e0 = e0;
      B.thr = e0 < 308 ? bits_of(pk(e0 + 1)) : ~std::uint64_t{0};
      // the band p(k) * (1 - 1e-13) < ax < p(k) * (1 + 1e-13) (the same double
      // operations); at most one power of ten (e0 or e0 + 1) is that close to a binade of width 2
      for (int k = e0; k <= e0 + 1 && k <= 308; ++k) {
        const double blo = pk(k) * (1 - 1e-13), bhi = pk(k) * (1 + 1e-13);
        if (bhi > lo2 && blo < hi2) {
          B.band_lo = bits_of(blo) + 1;
          B.band_w = static_cast<std::uint32_t>(bits_of(bhi) - bits_of(blo) - 1);  // (about 900)
        }
      }
    }
  }
};
// Built when the module loads (a namespace-scope object: no initialisation guard on each use).
inline const Tables kTables;
inline const Tables& pow10() { return kTables; }

// floor(log10(ax)) as numpy computes it.
inline int floor_log10(double ax) { return static_cast<int>(std::floor(std::log10(ax))); }

// floor(log10(ax)) for normal finite ax > 0 (as np.floor(np.log10(ax))): one table entry per binade and
// one comparison. Within 1e-13 (relative) of a power of ten, libm's log10 decides (it may round up to
// the power there).
inline int floor_log10_fast(double ax) {
  const std::uint64_t bits = bits_of(ax);
  const Tables::Binade& B = kTables.bin[bits >> 52];
  if (bits - B.band_lo < B.band_w) return floor_log10(ax);
  return B.e0 + (bits >= B.thr);
}

const char kDigitPairs[] =
    "00010203040506070809101112131415161718192021222324252627282930313233343536373839404142434445464748495051525354555657585960616263646566676869707172737475767778798081828384858687888990919293949596979899";

// pyarrow's layout of a shortest digit string D (n digits, no trailing zeros) with scientific exponent e.
// D must be readable for 48 bytes and o writable for 24 bytes beyond the text (fixed-size copies).
inline char* layout(char* o, bool neg, const char* D, int n, int e) {
  if (neg) *o++ = '-';
  if (e >= -6 && e <= 9) {
    const int dp = e + 1;
    if (dp <= 0) {
      *o++ = '0';
      *o++ = '.';
      for (int i = 0; i < -dp; ++i) *o++ = '0';
      std::memcpy(o, D, 24);  // fixed-size copies: the buffers have the slack
      o += n;
    } else if (dp < n) {
      std::memcpy(o, D, 24);
      o += dp;
      *o++ = '.';
      std::memcpy(o, D + dp, 24);
      o += n - dp;
    } else {
      std::memcpy(o, D, 24);
      o += n;
      for (int i = n; i < dp; ++i) *o++ = '0';
    }
  } else {
    *o++ = D[0];
    if (n > 1) {
      *o++ = '.';
      std::memcpy(o, D + 1, 24);
      o += n - 1;
    }
    *o++ = 'e';
    *o++ = e < 0 ? '-' : '+';
    int a = e < 0 ? -e : e;
    char tmp[4];
    int k = 0;
    do {
      tmp[k++] = static_cast<char>('0' + a % 10);
      a /= 10;
    } while (a);
    while (k) *o++ = tmp[--k];
  }
  return o;
}

// The shortest round-trip text of a double, in pyarrow's layout.
inline char* shortest(char* o, double v) {
  if (std::isnan(v)) {
    std::memcpy(o, "nan", 3);
    return o + 3;
  }
  if (std::isinf(v)) {
    if (v < 0) *o++ = '-';
    std::memcpy(o, "inf", 3);
    return o + 3;
  }
  if (v == 0) {
    if (std::signbit(v)) *o++ = '-';
    *o++ = '0';
    return o;
  }
  char buf[40];
  auto r = std::to_chars(buf, buf + sizeof buf, std::fabs(v), std::chars_format::scientific);
  // buf: d[.ddd]e(+|-)XX
  char D[48];
  int n = 0;
  const char* q = buf;
  for (; q < r.ptr && *q != 'e'; ++q)
    if (*q != '.') D[n++] = *q;
  int e = 0;
  const bool eneg = q + 1 < r.ptr && q[1] == '-';
  for (const char* c = q + 1; c < r.ptr; ++c)
    if (*c >= '0' && *c <= '9') e = 10 * e + (*c - '0');
  if (eneg) e = -e;
  while (n > 1 && D[n - 1] == '0') --n;
  return layout(o, std::signbit(v), D, n, e);
}

// round_significant(x, digits) then shortest(), with the digits taken from the rounded integer when
// the scaling is exact (|s| <= 22: the double is then the nearest one to m * 10^-s, whose shortest text is
// m's digits when digits <= 12, far from the 15.9 digits of a double), else through to_chars of the
// rounded double. Every value, the rare ones included; rounded() below takes the common ones first.
CSVFMT_NOINLINE inline char* rounded_slow(char* o, double x, int digits) {
  const Tables& t = kTables;
  const double ax = std::fabs(x);
  if (!(std::isfinite(x) && ax > 0)) return shortest(o, x);
  if (ax < 1e-300) return shortest(o, [&] {  // numpy's path exactly (subnormal range)
    const int e = floor_log10(ax);
    const int s = (digits - 1) - e;
    const int as = s < 0 ? -s : s;
    if (as >= 309) return x;
    const double sc = t.p[as];
    const double out = s >= 0 ? std::rint(x * sc) / sc : std::rint(x / sc) * sc;
    return std::isfinite(out) ? out : x;
  }());
  const int e = floor_log10_fast(ax);
  const int s = (digits - 1) - e;
  const int as = s < 0 ? -s : s;
  if (as >= 309) return shortest(o, x);
  const double sc = t.p[as];
  if (as <= 22 && digits <= 12) {
    const double m = s >= 0 ? std::rint(x * sc) : std::rint(x / sc);
    if (m == 0) return shortest(o, s >= 0 ? m / sc : m * sc);  // (underflow cannot happen here)
    std::uint64_t mi = static_cast<std::uint64_t>(std::fabs(m));
    char tmp[72];  // digits of mi, written from the end of the first 24 (48 readable bytes follow)
    char* end = tmp + 24;
    char* q = end;
    while (mi >= 100) {
      const unsigned r = static_cast<unsigned>(mi % 100);
      mi /= 100;
      q -= 2;
      std::memcpy(q, kDigitPairs + 2 * r, 2);
    }
    if (mi >= 10) {
      q -= 2;
      std::memcpy(q, kDigitPairs + 2 * mi, 2);
    } else {
      *--q = static_cast<char>('0' + mi);
    }
    const int L = static_cast<int>(end - q);
    int n = L;
    while (n > 1 && q[n - 1] == '0') --n;
    return layout(o, m < 0, q, n, L - 1 - s);
  }
  const double out = s >= 0 ? std::rint(x * sc) / sc : std::rint(x / sc) * sc;
  return shortest(o, std::isfinite(out) ? out : x);
}

// 10^k as integers, k = 0..16.
constexpr std::uint64_t kPow10u[17] = {1, 10, 100, 1000, 10000, 100000, 1000000, 10000000, 100000000,
                                       1000000000, 10000000000, 100000000000, 1000000000000, 10000000000000,
                                       100000000000000, 1000000000000000, 10000000000000000};

// The index (0..31) of the highest set bit of a nonzero w.
inline int top_bit(std::uint32_t w) {
#if defined(__GNUC__) || defined(__clang__)
  return 31 - __builtin_clz(w);
#else
  int k = 0;
  while (w >>= 1) ++k;
  return k;
#endif
}

// Text as little-endian 64-bit words: byte i of the word is character i of the text (the shifts below
// move the text by whole characters).
inline void store8(char* o, std::uint64_t w) {
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__
  w = __builtin_bswap64(w);
#endif
  std::memcpy(o, &w, 8);
}
constexpr std::uint64_t kZeroPoint = 0x3030303030302E30ULL;  // "0.000000"

#if CSVFMT_SIMD == 2
// The digits of m (`digits` of them) as the bytes 0..9, then zeros up to 16 bytes, and in n the number of
// digits of m up to its last nonzero one. With AVX-512 IFMA (D. Lemire's conversion): m * 10^(12 - digits)
// as two 6-digit halves h, one digit per 64-bit lane: frac = h * ceil(2^52 / 10^j) mod 2^52 is
// frac(h / 10^j) * 2^52 (the excess is below h / 2^52 < 2^-32, less than the 10^-j that the fraction is
// away from the next tenth), and the high part of 10 frac is the digit j places from the end; two
// multiplies and one permute for all 12.
inline __m128i decimal_digits(std::uint64_t m, int digits, int& n) {
  const std::uint64_t m12 = m * kPow10u[12 - digits];
  const std::uint64_t hi = m12 / 1000000, lo = m12 - hi * 1000000;
  const __m512i c = _mm512_setr_epi64(4503599628LL, 45035996274LL, 450359962738LL, 4503599627371LL, 45035996273705LL,
                                      450359962737050LL, 0, 0);  // ceil(2^52 / 10^j), j = 6..1; 0: a zero
  const __m512i zero = _mm512_setzero_si512(), ten = _mm512_set1_epi64(10);
  const __m512i fh = _mm512_madd52lo_epu64(zero, _mm512_set1_epi64(static_cast<long long>(hi)), c);
  const __m512i fl = _mm512_madd52lo_epu64(zero, _mm512_set1_epi64(static_cast<long long>(lo)), c);
  const __m512i dh = _mm512_madd52hi_epu64(zero, fh, ten), dl = _mm512_madd52hi_epu64(zero, fl, ten);
  // byte 0 of lanes 0..5 of dh, of lanes 0..5 of dl, then of lane 6 (0)
  const __m512i idx =
      _mm512_zextsi128_si512(_mm_setr_epi8(0, 8, 16, 24, 32, 40, 64, 72, 80, 88, 96, 104, 48, 48, 48, 48));
  const __m128i d = _mm512_castsi512_si128(_mm512_permutex2var_epi8(dh, idx, dl));
  n = top_bit(_mm_test_epi8_mask(d, d)) + 1;
  return d;
}
#elif CSVFMT_SIMD == 1
// The 16 decimal digits of M < 10^16 (leading zeros included) as the bytes 0..9, the first in byte 0, and
// in n the number of them up to the last nonzero one (M != 0). W. Mula's SSE2 conversion, with both 8-digit
// halves at once (one in each 64-bit lane, then one in each 128-bit half): no table, no branch.
inline __m128i digits16(std::uint64_t M, int& n) {
  const std::uint64_t hi = M / 100000000, lo = M - hi * 100000000;
  const __m128i v = _mm_set_epi64x(static_cast<long long>(lo), static_cast<long long>(hi));
  // abcd = v / 10^4 (v * ceil(2^45 / 10^4) >> 45 is exact for v < 10^8), efgh = v % 10^4
  const __m128i abcd = _mm_srli_epi64(_mm_mul_epu32(v, _mm_set1_epi64x(0xd1b71759)), 45);
  const __m128i efgh = _mm_sub_epi32(v, _mm_mul_epu32(abcd, _mm_set1_epi64x(10000)));
  // the 16-bit words [4 abcd, 4 efgh] of each lane, each repeated 4 times: [A A A A E E E E] for hi and lo
  const __m128i t = _mm_slli_epi64(_mm_or_si128(abcd, _mm_slli_epi64(efgh, 16)), 2);
  __m256i y = _mm256_shuffle_epi8(_mm256_broadcastsi128_si256(t),
                                  _mm256_setr_epi8(0, 1, 0, 1, 0, 1, 0, 1, 2, 3, 2, 3, 2, 3, 2, 3,  //
                                                   8, 9, 8, 9, 8, 9, 8, 9, 10, 11, 10, 11, 10, 11, 10, 11));
  // of 4 words 4 x (x < 10^4): x / 1000, x / 100, x / 10, x by two multiply-high steps, then minus 10
  // times the word before: the 4 digits of x
  const __m256i div = _mm256_setr_epi16(8389, 5243, 13108, -32768, 8389, 5243, 13108, -32768,  //
                                        8389, 5243, 13108, -32768, 8389, 5243, 13108, -32768);
  const __m256i shift = _mm256_setr_epi16(1 << 7, 1 << 11, 1 << 13, -32768, 1 << 7, 1 << 11, 1 << 13, -32768,  //
                                          1 << 7, 1 << 11, 1 << 13, -32768, 1 << 7, 1 << 11, 1 << 13, -32768);
  y = _mm256_mulhi_epu16(_mm256_mulhi_epu16(y, div), shift);
  y = _mm256_sub_epi16(y, _mm256_slli_epi64(_mm256_mullo_epi16(y, _mm256_set1_epi16(10)), 16));
  const __m128i d = _mm_packus_epi16(_mm256_castsi256_si128(y), _mm256_extracti128_si256(y, 1));
  const int zero = _mm_movemask_epi8(_mm_cmpeq_epi8(d, _mm_setzero_si128()));
  n = top_bit(~static_cast<std::uint32_t>(zero) & 0xffff) + 1;
  return d;
}
inline __m128i decimal_digits(std::uint64_t m, int digits, int& n) { return digits16(m * kPow10u[16 - digits], n); }
#endif

#if CSVFMT_SIMD
// pyarrow's fixed notation (decimal exponent -6 <= e <= 9) of the 16 digits d (the bytes 0..9: n digits,
// then zeros) in two stores, with one table row per e and no branch: "0.000000", then at o + k the
// characters of d as they are (e < 0: k = 1 - e, 0.000ddd) or with the point inserted after dp = e + 1
// digits (e >= 0: k = 0, ddd.ddd; an integer, n <= dp, ends before the point: ddd or ddd00). d[15] is a 0
// (digits <= 12): the point pushes out nothing.
struct PointTable {
  struct Row {
    std::int8_t shuffle[16];  // the byte of d at each place (-1: a zero byte, for the point)
    char add[16];             // then or-ed in: '0', and '.' at the point
    std::uint8_t end[17];     // by n: k + the length of the text from o + k
    std::uint8_t k;
  };
  Row row[16];  // by e + 6
  PointTable() {
    for (int e = -6; e <= 9; ++e) {
      Row& r = row[e + 6];
      const int dp = e + 1;
      r.k = static_cast<std::uint8_t>(e < 0 ? 1 - e : 0);
      for (int i = 0; i < 16; ++i) {
        r.shuffle[i] = static_cast<std::int8_t>(e < 0 || i < dp ? i : i == dp ? -1 : i - 1);
        r.add[i] = e >= 0 && i == dp ? '.' : '0';
      }
      // n digits, and the point if it falls inside them; an integer is dp digits long
      for (int n = 0; n <= 16; ++n) r.end[n] = static_cast<std::uint8_t>(r.k + (n > dp ? n + (e >= 0) : dp));
    }
  }
};
inline const PointTable kPoint;

inline char* fixed(char* o, __m128i d, int n, int e) {
  const PointTable::Row& r = kPoint.row[e + 6];
  const __m128i shuffle = _mm_loadu_si128(reinterpret_cast<const __m128i*>(r.shuffle));
  const __m128i add = _mm_loadu_si128(reinterpret_cast<const __m128i*>(r.add));
  store8(o, kZeroPoint);
  _mm_storeu_si128(reinterpret_cast<__m128i*>(o + r.k), _mm_or_si128(_mm_shuffle_epi8(d, shuffle), add));
  return o + r.end[n];
}
#else
// The characters [k, 16) of the 16-character text (a, b), for 0 < k < 16, as two words.
inline void shift_chars(std::uint64_t a, std::uint64_t b, int k, std::uint64_t& ta, std::uint64_t& tb) {
  if (k < 8) {
    ta = (a >> (8 * k)) | (b << (64 - 8 * k));
    tb = b >> (8 * k);
  } else {
    ta = b >> (8 * (k - 8));
    tb = 0;
  }
}

// pyarrow's fixed notation (decimal exponent -6 <= e <= 9) of the 16-character text (a, b): n digits,
// then '0's. o has 24 writable bytes of slack beyond the text.
inline char* fixed_words(char* o, std::uint64_t a, std::uint64_t b, int n, int e) {
  if (e < 0) {  // 0.000ddd
    store8(o, kZeroPoint);
    o += 1 - e;
    store8(o, a);
    store8(o + 8, b);
    return o + n;
  }
  const int dp = e + 1;  // ddd.ddd, or ddd / ddd00 for an integer
  store8(o, a);
  store8(o + 8, b);
  if (n <= dp) return o + dp;
  o[dp] = '.';
  std::uint64_t ta, tb;
  shift_chars(a, b, dp, ta, tb);
  store8(o + dp + 1, ta);
  store8(o + dp + 9, tb);
  return o + n + 1;
}

// The portable version: the 8 decimal digits of n < 10^8 (with leading zeros) as the values 0..9 in
// the bytes of a word, the first digit in byte 0: the 4-digit halves in the 32-bit lanes, then their
// 2-digit halves in the 16-bit lanes, then the single digits, each step one multiply for all lanes
// (x * 10486 >> 20 is x / 100 for x < 10^4, x * 103 >> 10 is x / 10 for x < 100; no lane carries into
// the next).
inline std::uint64_t digits8(std::uint32_t n) {
  const std::uint64_t x = (n / 10000) | (static_cast<std::uint64_t>(n % 10000) << 32);
  const std::uint64_t h = ((x * 10486) >> 20) & 0x0000007F0000007FULL;
  const std::uint64_t y = h | ((x - 100 * h) << 16);
  const std::uint64_t t = ((y * 103) >> 10) & 0x000F000F000F000FULL;
  return t | ((y - 10 * t) << 8);
}

struct Digits16 {
  std::uint64_t a, b;  // characters 0..7 and 8..15
};
inline Digits16 digits16(std::uint64_t M, int& n) {
  const std::uint64_t hi = digits8(static_cast<std::uint32_t>(M / 100000000));
  const std::uint64_t lo = digits8(static_cast<std::uint32_t>(M % 100000000));
  // the zero bytes at the high end of a (nonzero) word are the trailing zero digits
  auto zeros = [](std::uint64_t w) {
#if defined(__GNUC__) || defined(__clang__)
    return __builtin_clzll(w) >> 3;
#else
    int k = 0;
    while (!(w >> 56)) w <<= 8, ++k;
    return k;
#endif
  };
  n = lo ? 16 - zeros(lo) : 8 - zeros(hi);
  return {hi | 0x3030303030303030ULL, lo | 0x3030303030303030ULL};
}
// (as characters here: the portable layout works on them)
inline Digits16 decimal_digits(std::uint64_t m, int digits, int& n) { return digits16(m * kPow10u[16 - digits], n); }
inline char* fixed(char* o, Digits16 D, int n, int e) { return fixed_words(o, D.a, D.b, n, e); }
#endif

// The fast path, else rounded_slow(): for normal x at least 1e-300, away from powers of ten (so that e is
// the binade's decision), in fixed notation (-6 <= e <= 9, so |s| <= 17 and 10^|s| is exact), whose
// rounded integer m = rint(x * 10^s) (or rint(x / 10^-s)) has exactly `digits` digits (m = 10^digits after
// rounding up goes to rounded_slow): the decimal exponent is then e, and m's digits (trailing zeros
// dropped) are the shortest text, as in rounded_slow.
inline char* rounded(char* o, double x, int digits) {
  const Tables& t = kTables;
  const std::uint64_t bits = bits_of(x), abits = bits & 0x7fffffffffffffffULL;
  constexpr std::uint64_t kMin = 0x01a56e1fc2f8f359ULL;  // the bits of 1e-300
  constexpr std::uint64_t kMax = 0x7fefffffffffffffULL;  // DBL_MAX (above: inf and nan)
  if (abits - kMin <= kMax - kMin && static_cast<unsigned>(digits - 1) < 12) {
    const Tables::Binade& B = t.bin[abits >> 52];
    const int e = B.e0 + (abits >= B.thr);
    if (abits - B.band_lo >= B.band_w && static_cast<unsigned>(e + 6) <= 15) {
      const int s = (digits - 1) - e;
      // the operations of round_significant: y = x * 10^s (or x / 10^-s), rint(y) (|y| < 10^12 + 1)
      const double y = s >= 0 ? x * t.p[s] : x / t.p[-s];
#if CSVFMT_SIMD || (defined(__SSE2__) && !defined(CSVFMT_NO_SIMD))
      const std::int64_t r = _mm_cvtsd_si64(_mm_set_sd(y));  // rint(y), in the current rounding mode too
#else
      const auto r = static_cast<std::int64_t>(std::rint(y));
#endif
      const std::uint64_t neg = 0 - (bits >> 63);
      const std::uint64_t m = (static_cast<std::uint64_t>(r) ^ neg) - neg;  // |rint(y)| (y has x's sign)
      if (m - kPow10u[digits - 1] < kPow10u[digits] - kPow10u[digits - 1]) {
        int n;
        const auto D = decimal_digits(m, digits, n);  // m's digits, then zeros
        *o = '-';
        o += bits >> 63;
        return fixed(o, D, n, e);
      }
    }
  }
  return rounded_slow(o, x, digits);
}

}  // namespace csvfmt
