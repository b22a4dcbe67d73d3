// The estimate CSV formatter of piezo_uio._core (included by core.cpp), in its own file so that it can
// change without touching the bindings.
#pragma once

#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>

// ------------------------------------------------------------------------------------------------
// Estimate CSV formatting (the text of piezo_uio.logio.format_csv_block, without numpy / pyarrow):
// each value rounded as round_significant(x, digits) does (same floating-point operations), then
// written in its shortest round-trip form in pyarrow's layout: fixed notation for decimal exponents
// -6..9, else d.ddde+XX / d.ddde-X; "nan", "inf", "-inf"; "-0" for negative zero.
namespace csvfmt {

struct Pow10 {
  double p[309];
  double neg[309];  // the double nearest 10^-k (as float("1e-k"))
  Pow10() {
    for (int k = 0; k < 309; ++k) {
      p[k] = std::strtod(("1e" + std::to_string(k)).c_str(), nullptr);
      neg[k] = std::strtod(("1e-" + std::to_string(k)).c_str(), nullptr);
    }
  }
};
const Pow10& pow10() {
  static const Pow10 t;
  return t;
}

// floor(log10(ax)) as numpy computes it.
inline int floor_log10(double ax) { return static_cast<int>(std::floor(std::log10(ax))); }

// floor(log10(ax)) for finite ax > 0 (as np.floor(np.log10(ax))): from the binary exponent and the table.
// Within 1e-13 (relative) of a power of ten, libm's log10 decides (it may round up to the power there).
inline int floor_log10_fast(double ax) {
  std::uint64_t bits;
  std::memcpy(&bits, &ax, sizeof bits);
  const int b = static_cast<int>((bits >> 52) & 0x7ff) - 1022;  // ax = f * 2^b, f in [0.5, 1) (normal ax)
  int e = ((b - 1) * 78913) >> 18;  // about floor((b - 1) log10(2)); corrected below
  const Pow10& t = pow10();
  auto p = [&t](int k) { return k >= 0 ? t.p[k] : t.neg[-k]; };
  while (e + 1 <= 308 && ax >= p(e + 1)) ++e;
  while (e > -308 && ax < p(e)) --e;  // (ax >= 1e-300 here: e stays within the tables)
  // near a power of ten (either side), libm decides, as in numpy
  if (ax < p(e) * (1 + 1e-13) || (e + 1 <= 308 && ax > p(e + 1) * (1 - 1e-13))) return floor_log10(ax);
  return e;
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
// rounded double.
inline char* rounded(char* o, double x, int digits) {
  const double ax = std::fabs(x);
  if (!(std::isfinite(x) && ax > 0)) return shortest(o, x);
  if (ax < 1e-300) return shortest(o, [&] {  // numpy's path exactly (subnormal range)
    const int e = floor_log10(ax);
    const int s = (digits - 1) - e;
    const int as = s < 0 ? -s : s;
    if (as >= 309) return x;
    const double sc = pow10().p[as];
    const double out = s >= 0 ? std::rint(x * sc) / sc : std::rint(x / sc) * sc;
    return std::isfinite(out) ? out : x;
  }());
  const int e = floor_log10_fast(ax);
  const int s = (digits - 1) - e;
  const int as = s < 0 ? -s : s;
  if (as >= 309) return shortest(o, x);
  const double sc = pow10().p[as];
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

}  // namespace csvfmt
