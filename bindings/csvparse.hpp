// piezo_uio._core.parse_csv_block: the compiled parser of the simple CSV blocks of logs.csv_reader.CsvSource.
//
// It accepts exactly what the slow path (CsvSource._parse_slow with _cell_value) accepts in a
// block of plain data rows, and gives the same numbers bit for bit; on anything else it returns None and
// the caller falls back (pyarrow, then the slow path, which finds the line and column of a problem). So
// the parser never has to be right about an error, only about refusing: every check below refuses.
//
// The numbers: Python's float() is correctly rounded, and so is this: Clinger's fast path (a mantissa of
// at most 2^53 and a decimal exponent within +-22: one IEEE multiplication or division of two exact
// doubles, hence correctly rounded) covers the logs' usual numbers (up to 15 digits); anything else goes
// to std::from_chars (libstdc++ 12: fast_float with its big-number fallback, correctly rounded), with its
// out-of-range results mapped to Python's (inf on overflow, 0 on underflow).
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include "outbuf.hpp"

#include <algorithm>
#include <atomic>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <system_error>
#include <thread>
#include <vector>

namespace csvparse {

namespace py = pybind11;

constexpr int kCols = 7;  // t, Uy, Uz, y, z, Fy, Fz (piezo_uio.logs.schema.ALL_COLUMNS)

// 10^0 .. 10^22: every one exact in a double (the limit of Clinger's fast path)
constexpr double kPow10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
                               1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
constexpr std::uint64_t kPow10Int[9] = {1, 10, 100, 1000, 10000, 100000, 1000000, 10000000, 100000000};
constexpr int kMaxDigits = 19;  // a mantissa of at most 19 digits fits in 64 bits

inline bool is_digit(char c) { return static_cast<unsigned char>(c - '0') < 10; }
inline char lower(char c) { return static_cast<char>(c | 0x20); }  // for letters only

// Case-insensitive match of the lower-case ASCII word w at p. Stops at the first mismatch, so it never
// reads past the '\n' that ends every line (no letter matches it).
inline bool match_word(const char* p, const char* w) {
  for (; *w; ++p, ++w)
    if (lower(*p) != *w) return false;
  return true;
}

// The value of 8 digits 0..9, one per byte, the first (most significant) in the lowest byte (SWAR: three
// multiplications instead of eight dependent multiply-adds).
inline std::uint64_t eight_digits(std::uint64_t v) {
  v = v * 10 + (v >> 8);  // pairs
  return (((v & 0x000000FF000000FFull) * 0x000F424000000064ull) +
          (((v >> 16) & 0x000000FF000000FFull) * 0x0000271000000001ull)) >> 32;
}

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__
constexpr bool kSwar = false;  // the 8-byte digit runs below read the first byte as the lowest one
#else
constexpr bool kSwar = true;
#endif

// Index of the first byte of a nonzero mask of byte bits (little-endian: the lowest set bit).
inline int first_byte(std::uint64_t mask) {
#if defined(__GNUC__) || defined(__clang__)
  return __builtin_ctzll(mask) >> 3;
#else
  int k = 0;
  while (!(mask & 0xFF)) {
    mask >>= 8;
    ++k;
  }
  return k;
#endif
}

// The digits at p: added to *m while the mantissa has at most kMaxDigits digits, counted in *count.
// Returns the first byte that is not a digit. 8 bytes at a time (a digit run of the usual length then
// costs one or two unpredictable branches, not one per digit) while p + 8 <= safe (the end of the
// readable buffer: the bytes after the run are loaded but not used).
inline const char* digits(const char* p, const char* safe, std::uint64_t* m, int* count) {
  while (kSwar && p + 8 <= safe) {
    std::uint64_t w;
    std::memcpy(&w, p, 8);
    const std::uint64_t x = w ^ 0x3030303030303030ull;  // a digit byte becomes 0..9, any other >= 10
    // bit 7 of each byte: set unless the byte is < 10 (the low 7 bits + 0x76 cannot carry into the next byte)
    const std::uint64_t non =
        (((x & 0x7F7F7F7F7F7F7F7Full) + 0x7676767676767676ull) | x) & 0x8080808080808080ull;
    const int n = non ? first_byte(non) : 8;
    if (n == 0) return p;
    if (*count + n <= kMaxDigits) *m = *m * kPow10Int[n] + eight_digits(x << (64 - 8 * n));
    *count += n;
    p += n;
    if (n < 8) return p;
  }
  for (; is_digit(*p); ++p) {  // near the end of the buffer (or big-endian)
    if (*count < kMaxDigits) *m = 10 * *m + static_cast<std::uint64_t>(*p - '0');
    ++*count;
  }
  return p;
}

// Python's float() of the unsigned decimal number [text, stop) when std::from_chars reports it out of
// range: inf when its decimal exponent is positive, else 0 (only far beyond 1e308 or below 1e-324 is it
// out of range, so the sign of the exponent decides). Rare: out of the hot loop.
[[gnu::noinline, gnu::cold]] inline double out_of_range(const char* text, const char* stop) {
  long lead = 0;  // the decimal exponent of the first nonzero digit, + 1
  bool seen = false;
  const char* p = text;
  for (; is_digit(*p); ++p)
    if (seen || *p != '0') {
      seen = true;
      ++lead;
    }
  if (*p == '.')
    for (++p; is_digit(*p) && !seen; ++p) {
      if (*p != '0') seen = true;
      else --lead;
    }
  while (p < stop && *p != 'e' && *p != 'E') ++p;
  long exp = 0;
  if (p < stop) {
    ++p;
    const bool eneg = *p == '-';
    if (*p == '+' || *p == '-') ++p;
    for (; p < stop; ++p)
      if (exp < 100000000) exp = 10 * exp + (*p - '0');
    if (eneg) exp = -exp;
  }
  return lead + exp > 0 ? std::numeric_limits<double>::infinity() : 0.0;
}

// One wanted cell starting at p (the field's first byte). On success returns the byte after the cell (the
// delimiter, '\n', or the '\r' of a CRLF) and sets *v (*empty: the cell was empty, NaN); nullptr when the
// cell does not match csv_reader._NUM_RE after stripping spaces and tabs (or is blank). The grammar:
//   [+-]? ( (\d+\.?\d* | \.\d+) ([eE][+-]?\d+)? | inf | infinity | nan (\([A-Za-z0-9_]*\))? )
[[gnu::always_inline]] inline const char* parse_cell(const char* p, const char* safe, char delim, double* v, bool* empty) {
  *empty = false;
  if (*p == delim || *p == '\n' || (*p == '\r' && p[1] == '\n')) {
    *empty = true;
    *v = std::numeric_limits<double>::quiet_NaN();
    return p;
  }
  while ((*p == ' ' || *p == '\t') && *p != delim) ++p;
  bool neg = false;
  if (*p == '+' || *p == '-') neg = *p++ == '-';
  double x;
  if (is_digit(*p) || *p == '.') {
    const char* const text = p;  // the unsigned number, for from_chars
    std::uint64_t m = 0;
    int count = 0;
    p = digits(p, safe, &m, &count);
    const int n_int = count;
    if (*p == '.') p = digits(p + 1, safe, &m, &count);
    if (count == 0) return nullptr;  // "." or ".e5": no digit
    long exp = 0;
    if (*p == 'e' || *p == 'E') {
      ++p;
      bool eneg = false;
      if (*p == '+' || *p == '-') eneg = *p++ == '-';
      if (!is_digit(*p)) return nullptr;  // "1e", "1e+"
      for (; is_digit(*p); ++p)
        if (exp < 100000) exp = 10 * exp + (*p - '0');  // saturated: far beyond any double's exponent
      if (eneg) exp = -exp;
    }
    const long e10 = exp - (count - n_int);  // the value is m * 10^e10 (when count <= kMaxDigits)
    if (count <= kMaxDigits && m == 0) {
      x = 0.0;  // whatever the exponent (Python: float("0e999") == 0.0)
    } else if (count <= kMaxDigits && m <= (std::uint64_t(1) << 53) && e10 >= -22 && e10 <= 22) {
      const double dm = static_cast<double>(m);  // exact
      x = e10 >= 0 ? dm * kPow10[e10] : dm / kPow10[-e10];
    } else {
      double y = 0;  // (its own variable: x stays in a register on the fast path)
      const auto r = std::from_chars(text, p, y, std::chars_format::general);
      if (r.ptr != p) return nullptr;  // from_chars disagrees about the extent: doubt
      if (r.ec == std::errc::result_out_of_range)
        y = out_of_range(text, p);
      else if (r.ec != std::errc())
        return nullptr;
      x = y;
    }
  } else if (match_word(p, "inf")) {
    p += 3;
    if (match_word(p, "inity")) p += 5;
    x = std::numeric_limits<double>::infinity();
  } else if (match_word(p, "nan")) {
    p += 3;
    if (*p == '(') {
      ++p;
      while (is_digit(*p) || (lower(*p) >= 'a' && lower(*p) <= 'z') || *p == '_') ++p;
      if (*p != ')') return nullptr;
      ++p;
    }
    x = std::numeric_limits<double>::quiet_NaN();  // whatever the sign: the slow path gives math.nan
    neg = false;
  } else {
    return nullptr;
  }
  while ((*p == ' ' || *p == '\t') && *p != delim) ++p;
  if (!(*p == delim || *p == '\n' || (*p == '\r' && p[1] == '\n'))) return nullptr;
  *v = neg ? -x : x;  // exact: rounding to nearest is symmetric
  return p;
}

constexpr std::int8_t kSkip = -1;    // a field no column reads
constexpr std::int8_t kShared = -2;  // a field read by several columns (a column mapping can do that)

struct Layout {
  char delim;
  int n_fields;
  const std::int8_t* field_col;    // per field: the column reading it, kSkip or kShared
  const std::uint8_t* field_mask;  // per field: bit k set when column k reads it
  std::uint8_t absent;             // bit k set when column k is in no field (NaN)
  const char* safe;                // end of the readable buffer (for 8-byte loads)
  unsigned char stops[256];        // nonzero: a byte that ends a skipped cell (delimiter, '\n', '\r', '"')
};

// Rows of the lines [p, end) (whole lines, end just after a '\n') into out (kCols per row). False on
// anything outside the simple form, or when *stop is set (another part failed).
inline bool parse_rows(const Layout& L, const char* p, const char* end, double* out, std::int64_t rows,
                       const std::atomic<bool>* stop) {
  const double qnan = std::numeric_limits<double>::quiet_NaN();
  const char delim = L.delim;
  const int last = L.n_fields - 1;
  for (std::int64_t r = 0; r < rows; ++r, out += kCols) {
    if ((r & 4095) == 0 && stop->load(std::memory_order_relaxed)) return false;
    if (p >= end) return false;  // fewer lines than counted (cannot happen: a line ends at each '\n')
    // a blank line or a comment: the slow path skips it, so rows != lines
    if (*p == '\n' || *p == '\r' || *p == '#') return false;
    if (L.absent)
      for (int k = 0; k < kCols; ++k)
        if (L.absent >> k & 1) out[k] = qnan;
    for (int f = 0;; ++f) {
      const int col = L.field_col[f];
      if (col != kSkip) {
        double v;
        bool empty;
        p = parse_cell(p, L.safe, delim, &v, &empty);
        if (!p) return false;
        const std::uint8_t mask = L.field_mask[f];
        if (empty && (mask & 1)) return false;  // an empty t: the slow path reports it
        if (col >= 0) {
          out[col] = v;
        } else {
          for (int k = 0; k < kCols; ++k)
            if (mask >> k & 1) out[k] = v;
        }
      } else {
        while (!L.stops[static_cast<unsigned char>(*p)]) ++p;  // cells of other fields: only counted
      }
      const char c = *p;
      if (c == delim) {
        if (f == last) return false;  // a long row
        ++p;
        continue;
      }
      if (c == '\r') {
        if (p[1] != '\n') return false;  // a bare CR (a line break for pyarrow, not for the slow path)
        ++p;
      } else if (c != '\n') {
        return false;  // a quote
      }
      if (f != last) return false;  // a short row
      ++p;
      break;
    }
  }
  return p == end;
}

// '\n' bytes in [p, q): a plain loop that the compiler vectorises (the pre-pass over the whole block).
inline std::int64_t count_newlines(const char* p, const char* q) {
  std::int64_t n = 0;
  while (q - p >= 256) {  // per 256 bytes: a byte counter the vectoriser keeps in registers
    unsigned char c = 0;
    for (int i = 0; i < 255; ++i) c = static_cast<unsigned char>(c + (p[i] == '\n'));
    n += c + (p[255] == '\n');
    p += 256;
  }
  for (; p < q; ++p) n += *p == '\n';
  return n;
}

// A PyBUF_SIMPLE view (contiguous bytes, read-only, no copy), released on scope exit.
struct ByteView {
  Py_buffer view{};
  explicit ByteView(const py::buffer& b) {
    if (PyObject_GetBuffer(b.ptr(), &view, PyBUF_SIMPLE) != 0) throw py::error_already_set();
  }
  ~ByteView() { PyBuffer_Release(&view); }
  ByteView(const ByteView&) = delete;
  ByteView& operator=(const ByteView&) = delete;
};

inline py::object parse_csv_block(const py::buffer& buf, py::ssize_t lo, py::ssize_t end,
                                  const std::vector<int>& col_index, int n_fields, const std::string& delimiter,
                                  int threads, const py::object& out_obj = py::none()) {
  if (col_index.size() != static_cast<std::size_t>(kCols))
    throw py::value_error("col_index: expected 7 field indices (t, Uy, Uz, y, z, Fy, Fz; -1 when absent)");
  if (n_fields < 1) throw py::value_error("n_fields must be >= 1");
  if (delimiter.size() != 1 || (delimiter[0] != ',' && delimiter[0] != ';' && delimiter[0] != '\t'))
    throw py::value_error("delimiter must be one of ',', ';' or a tab");
  if (threads < 1) throw py::value_error("threads must be >= 1");
  for (int i : col_index)
    if (i < -1 || i >= n_fields) throw py::value_error("col_index: a field index outside -1 .. n_fields - 1");
  ByteView bv(buf);
  const auto size = static_cast<py::ssize_t>(bv.view.len);
  if (lo < 0 || end < lo || end > size) throw py::value_error("lo, end: not a range within the buffer");
  const char* data = static_cast<const char*>(bv.view.buf);
  if (col_index[0] < 0) return py::none();  // no t: not a log block the callers make
  if (end == lo) return py::array_t<double>(std::vector<py::ssize_t>{0, kCols});
  if (data[end - 1] != '\n') return py::none();  // not whole lines

  Layout L{};
  L.delim = delimiter[0];
  L.n_fields = n_fields;
  L.safe = data + size;
  for (unsigned char c : {static_cast<unsigned char>(L.delim), static_cast<unsigned char>('\n'),
                          static_cast<unsigned char>('\r'), static_cast<unsigned char>('"')})
    L.stops[c] = 1;
  std::vector<std::int8_t> field_col(static_cast<std::size_t>(n_fields), kSkip);
  std::vector<std::uint8_t> field_mask(static_cast<std::size_t>(n_fields), 0);
  for (int k = 0; k < kCols; ++k) {
    const int f = col_index[k];
    if (f < 0) {
      L.absent |= static_cast<std::uint8_t>(1u << k);
      continue;
    }
    field_col[f] = field_mask[f] ? kShared : static_cast<std::int8_t>(k);
    field_mask[f] |= static_cast<std::uint8_t>(1u << k);
  }
  L.field_col = field_col.data();
  L.field_mask = field_mask.data();

  // Pre-pass (one row per line): the parts start at the first line start at or after an equal share of
  // the bytes; the lines before each start size the output and place each part's rows in it. Parts of
  // fewer than ~16k rows are not worth a thread (starting one costs tens of microseconds).
  const char* const b0 = data + lo;
  const char* const b1 = data + end;
  const py::ssize_t len = end - lo;
  int nparts = std::max(1, std::min(threads, 64));
  if (len < py::ssize_t(nparts) * 16384 * 24) nparts = 1;  // (a row has at least ~24 bytes in practice)
  std::vector<const char*> part_at(nparts + 1, b1);
  std::vector<std::int64_t> part_row(nparts + 1, 0);
  part_at[0] = b0;
  for (int k = 1; k < nparts; ++k) {
    const char* s = std::max(part_at[k - 1], b0 + len * k / nparts - 1);
    // the '\n' ending the line that holds s (there is one: b1[-1]); b1 when s is already there
    part_at[k] = s < b1 ? static_cast<const char*>(std::memchr(s, '\n', static_cast<std::size_t>(b1 - s))) + 1 : b1;
  }
  for (int k = 0; k < nparts; ++k) part_row[k + 1] = part_row[k] + count_newlines(part_at[k], part_at[k + 1]);
  const std::int64_t rows = part_row[nparts];

  // the output: a new array, or the first rows of the caller's reusable (M >= rows, 7) buffer (a block
  // of fresh memory costs page faults comparable to the parse itself)
  // a buffer too short for this block: a new array, as without one
  const bool fits = !out_obj.is_none() && py::isinstance<py::array>(out_obj) &&
                    py::reinterpret_borrow<py::array>(out_obj).ndim() == 2 &&
                    py::reinterpret_borrow<py::array>(out_obj).shape(0) >= rows;
  const auto out = outbuf::rows<double>(fits ? out_obj : py::none(), static_cast<py::ssize_t>(rows), kCols, "out");
  double* o = out.data;
  std::atomic<bool> failed{false};
  {
    py::gil_scoped_release release;
    auto work = [&](int k) {
      const bool ok = parse_rows(L, part_at[k], part_at[k + 1], o + part_row[k] * kCols,
                                 part_row[k + 1] - part_row[k], &failed);
      if (!ok) failed.store(true, std::memory_order_relaxed);
    };
    std::vector<std::thread> pool;
    int started = 1;
    try {
      pool.reserve(nparts - 1);
      for (; started < nparts; ++started) pool.emplace_back(work, started);
    } catch (...) {  // no thread to be had: the parts without one are parsed here
    }
    for (int k = started; k < nparts; ++k) work(k);
    work(0);
    for (auto& th : pool) th.join();
  }
  if (failed.load()) return py::none();
  return out.array;
}

}  // namespace csvparse
