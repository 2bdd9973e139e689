/* Fast, strict parsing of the numbers of a BVH motion section (used by motionc.sources.bvh when a C
 * compiler is available; numpy parses otherwise). Tokens are separated by ASCII whitespace and must
 * be decimal numbers: [+-] digits [. digits] [(e|E) [+-] digits] (or [+-] . digits ...).
 *
 * Results are correctly rounded: numbers with at most 15 significant digits and a small decimal
 * exponent take Clinger's exact fast path (one correctly rounded multiplication or division of two
 * exactly represented doubles); all others go to strtod. */
#include <stdlib.h>

static const double P10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
                               1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

static int is_space(char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' || c == '\f'; }

/* Parses the token s[0..n) into *out; returns 0 if it is not a decimal number. */
static int parse_token(const char* s, long n, double* out) {
  long i = 0;
  int neg = 0, digits = 0, sig = 0, frac = 0, exp = 0, eneg = 0, edigits = 0;
  unsigned long long m = 0;
  if (i < n && (s[i] == '+' || s[i] == '-')) neg = s[i++] == '-';
  for (; i < n && s[i] >= '0' && s[i] <= '9'; ++i, ++digits) {
    if (m || s[i] != '0') ++sig;
    if (sig <= 19) m = m * 10 + (unsigned long long)(s[i] - '0');
    else ++exp;
  }
  if (i < n && s[i] == '.') {
    for (++i; i < n && s[i] >= '0' && s[i] <= '9'; ++i, ++digits) {
      if (m || s[i] != '0') ++sig;
      if (sig <= 19) { m = m * 10 + (unsigned long long)(s[i] - '0'); ++frac; }
    }
  }
  if (!digits) return 0;
  if (i < n && (s[i] == 'e' || s[i] == 'E')) {
    int e = 0;
    ++i;
    if (i < n && (s[i] == '+' || s[i] == '-')) eneg = s[i++] == '-';
    for (; i < n && s[i] >= '0' && s[i] <= '9'; ++i, ++edigits) if (e < 100000) e = e * 10 + (s[i] - '0');
    if (!edigits) return 0;
    exp += eneg ? -e : e;
  }
  if (i != n) return 0;
  exp -= frac;
  if (sig <= 15 && exp >= -22 && exp <= 22) {
    double v = (double)m; /* exact: m < 10^15 < 2^53 */
    v = exp >= 0 ? v * P10[exp] : v / P10[-exp];
    *out = neg ? -v : v;
    return 1;
  }
  {
    char buf[512];
    char* end;
    if (n >= (long)sizeof buf) return 0;
    for (i = 0; i < n; ++i) buf[i] = s[i];
    buf[n] = 0;
    *out = strtod(buf, &end);
    return end == buf + n;
  }
}

/* Parses up to max numbers of s[0..len). Returns how many were parsed, or -(i+1) when token i is
 * not a number, or -(max+1) when there are more than max numbers. */
long motionc_parse_doubles(const char* s, long len, double* out, long max) {
  long i = 0, n = 0;
  while (i < len) {
    long start;
    while (i < len && is_space(s[i])) ++i;
    if (i >= len) break;
    start = i;
    while (i < len && !is_space(s[i])) ++i;
    if (n >= max) return -(max + 1);
    if (!parse_token(s + start, i - start, out + n)) return -(n + 1);
    ++n;
  }
  return n;
}
