/*
 * fuzz_parser.c - fuzzes the firmware's command path (lk_line -> lk_parse ->
 * lk_dev_apply) with random and mutated lines, byte by byte, as the UART
 * delivers them. Built with AddressSanitizer and UBSan (firmware/Makefile).
 *
 * For every complete line it checks, against an independent reference of the
 * grammar written here from firmware/PROTOCOL.md (tokens split with strspn,
 * numbers classified by pattern and valued with strtod, in double precision):
 *   - a non-blank line gets exactly one reply, a blank line none;
 *   - a line the reference calls malformed gets "ERR <code> ...", with the
 *     reference's code (1 unknown/bad character, 2 bad number/argument count,
 *     3 out of range, 4 too long, 5 fault latched);
 *   - an ERR reply leaves the whole device state byte-for-byte unchanged
 *     (in particular the PWM, mode and setpoint: no actuation);
 *   - a valid line gets "OK <CMD>", and V/SP/TS/WD/STREAM report the value.
 * Between lines the device ticks (random encoder, current, driver-fault input),
 * so lines also arrive with faults latched.
 *
 * usage: fuzz_parser [LINES [SEED]]   (default 200000 lines, seed 1)
 */
#define _POSIX_C_SOURCE 200809L
#include <ctype.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "lk_dev.h"
#include "lk_line.h"

/* ---- deterministic RNG (xorshift64*) ---------------------------------------- */
static uint64_t rng_state = 1;
static uint32_t rnd(void)
{
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return (uint32_t)((rng_state * 2685821657736338717ULL) >> 32);
}
static uint32_t below(uint32_t n) { return n ? rnd() % n : 0; }

/* ---- the reference ---------------------------------------------------------- */
enum { REF_BLANK = -1, REF_OK = 0 };

typedef struct {
    int code;           /* REF_BLANK, REF_OK or the ERR code 1..5 */
    int ambiguous;      /* a value within float rounding of a limit: OK or ERR 3 both fine */
    char cmd[8];        /* command name when OK */
    double value;       /* V, SP, TS, WD, STREAM argument */
} ref_t;

/* number pattern [+-]?(D+(.D*)?|.D+); returns 0 if it does not match */
static int is_real(const char *s)
{
    const char *p = s;
    int digits = 0;
    if (*p == '+' || *p == '-')
        p++;
    while (isdigit((unsigned char)*p)) { p++; digits++; }
    if (*p == '.') {
        p++;
        while (isdigit((unsigned char)*p)) { p++; digits++; }
    }
    return *p == '\0' && digits > 0;
}

static int is_integer(const char *s)
{
    const char *p = s;
    if (*p == '+' || *p == '-')
        p++;
    if (!*p)
        return 0;
    while (*p)
        if (!isdigit((unsigned char)*p++))
            return 0;
    return 1;
}

/* more than 9 integer digits after leading zeros? */
static int too_large(const char *s)
{
    const char *p = s;
    int n = 0;
    if (*p == '+' || *p == '-')
        p++;
    while (*p == '0')
        p++;
    while (isdigit((unsigned char)*p++))
        n++;
    return n > 9;
}

/* inside [lo, hi] with float-rounding slack: returns 1 in, 0 out, -1 ambiguous */
static int in_range(double v, double lo, int lo_open, double hi)
{
    double tol = 1e-6 * (fabs(v) + 1.0);
    if ((v != lo && fabs(v - lo) <= tol) || (v != hi && fabs(v - hi) <= tol))
        return -1;
    if (lo_open ? v <= lo : v < lo)
        return 0;
    return v <= hi;
}

static ref_t reference(const unsigned char *line, size_t len, int fault_latched, int ts_ms)
{
    ref_t r;
    char buf[256], *tok[70];
    int ntok = 0, syntax = 0, range = 0, amb = 0;
    size_t k;
    memset(&r, 0, sizeof r);

    if (len > 63) {
        r.code = 4;
        return r;
    }
    for (k = 0; k < len; k++)
        if (line[k] < 0x20 || line[k] > 0x7e) {
            r.code = 1;
            return r;
        }
    memcpy(buf, line, len);
    buf[len] = '\0';
    {
        char *p = buf;
        while (*p) {
            p += strspn(p, " ");
            if (!*p)
                break;
            tok[ntok++] = p;
            p += strcspn(p, " ");
            if (*p)
                *p++ = '\0';
        }
    }
    if (ntok == 0) {
        r.code = REF_BLANK;
        return r;
    }
    {
        static const struct { const char *name; int lo, hi; } table[] = {
            {"ID", 0, 0}, {"PING", 0, 0}, {"STOP", 0, 0}, {"CLR", 0, 0}, {"ZERO", 0, 0},
            {"V", 1, 1}, {"SP", 1, 1}, {"TS", 1, 1}, {"WD", 1, 1}, {"STREAM", 1, 1},
            {"PI", 3, 4}, {"POS", 1, 1}, {"PP", 4, 4}, {"PC", 3, 4}, {"SINE", 3, 5},
        };
        int found = -1;
        for (k = 0; k < sizeof table / sizeof table[0]; k++)
            if (!strcmp(tok[0], table[k].name))
                found = (int)k;
        if (found < 0) {
            r.code = 1;
            return r;
        }
        if (ntok - 1 < table[found].lo || ntok - 1 > table[found].hi) {
            r.code = 2;
            return r;
        }
        strcpy(r.cmd, tok[0]);
    }

    if (!strcmp(r.cmd, "V") || !strcmp(r.cmd, "SP")) {
        if (!is_real(tok[1])) syntax = 1;
        else if (too_large(tok[1])) range = 1;
        else {
            r.value = strtod(tok[1], NULL);
            if (!strcmp(r.cmd, "SP")) {
                int in = in_range(r.value, -1000, 0, 1000);
                range = in == 0;
                amb = in < 0;
            }
        }
    } else if (!strcmp(r.cmd, "TS") || !strcmp(r.cmd, "WD") || !strcmp(r.cmd, "STREAM")) {
        if (!is_real(tok[1]) || !is_integer(tok[1])) syntax = 1;
        else if (too_large(tok[1])) range = 1;
        else {
            long v = strtol(tok[1], NULL, 10);
            r.value = (double)v;
            if (!strcmp(r.cmd, "TS")) range = v < 1 || v > 1000;
            else if (!strcmp(r.cmd, "WD")) range = v < 50 || v > 5000;
            else range = v != 0 && v != 1;
        }
    } else if (!strcmp(r.cmd, "PI")) {
        const char *mode = tok[3];
        int nums[3] = {1, 2, 4};
        double val[5] = {0};
        for (k = 0; k < 3; k++) {
            int t = nums[k];
            if (t >= ntok)
                continue;
            if (!is_real(tok[t])) syntax = 1;
            else if (too_large(tok[t])) range = 1;
            else val[t] = strtod(tok[t], NULL);
        }
        if (strcmp(mode, "none") && strcmp(mode, "conditional") && strcmp(mode, "backcalc"))
            syntax = 1;
        if (!syntax && !range) {
            int in = in_range(val[1], 0, 1, 1000);          /* kc in (0, 1000] */
            range |= in == 0; amb |= in < 0;
            in = in_range(val[2], 0, 0, 1000);              /* ti in [0, 1000] */
            range |= in == 0; amb |= in < 0;
            if (ntok == 5) {
                in = in_range(val[4], 0, 1, 1000);          /* tt in (0, 1000] */
                range |= in == 0; amb |= in < 0;
            }
        }
    } else if (!strcmp(r.cmd, "POS")) {
        if (!is_real(tok[1]) || !is_integer(tok[1])) syntax = 1;
        else if (too_large(tok[1])) range = 1;
        else {
            long v = strtol(tok[1], NULL, 10);
            r.value = (double)v;
            range = v < -1000000L || v > 1000000L;
        }
    } else if (!strcmp(r.cmd, "PP") || !strcmp(r.cmd, "PC")) {
        /* PP kp ti td db, PC kp wmax db [ff]: reals, an integer dead band, (PC) a real ff */
        int pp = !strcmp(r.cmd, "PP"), nreal = pp ? 3 : 2, in;
        double val[4] = {0}, ff = 0;
        long db = 0;
        for (k = 1; k <= (size_t)nreal; k++) {
            if (!is_real(tok[k])) syntax = 1;
            else if (too_large(tok[k])) range = 1;
            else val[k] = strtod(tok[k], NULL);
        }
        if (!pp && ntok == 5) {
            if (!is_real(tok[4])) syntax = 1;
            else if (too_large(tok[4])) range = 1;
            else ff = strtod(tok[4], NULL);
        }
        if (!is_real(tok[nreal + 1]) || !is_integer(tok[nreal + 1])) syntax = 1;
        else if (too_large(tok[nreal + 1])) range = 1;
        else db = strtol(tok[nreal + 1], NULL, 10);
        if (!syntax && !range) {
            in = in_range(val[1], 0, 1, 1000);              /* kp in (0, 1000] */
            range |= in == 0; amb |= in < 0;
            in = pp ? in_range(val[2], 0, 0, 1000) : in_range(val[2], 0, 1, 1000);   /* ti, wmax */
            range |= in == 0; amb |= in < 0;
            if (pp) {
                in = in_range(val[3], 0, 0, 1000);          /* td in [0, 1000] */
                range |= in == 0; amb |= in < 0;
            }
            range |= db < 0 || db > 1000;
            if (!pp) {
                in = in_range(ff, 0, 0, 1);                 /* ff in [0, 1] */
                range |= in == 0; amb |= in < 0;
            }
        }
    } else if (!strcmp(r.cmd, "SINE")) {
        /* SINE off amp f [f1 T]; f <= 500 Hz and <= 500/TS (Nyquist) */
        double val[6] = {0};
        int in;
        if (ntok != 4 && ntok != 6) {
            r.code = 2;
            return r;
        }
        for (k = 1; k < (size_t)ntok; k++) {
            if (!is_real(tok[k])) syntax = 1;
            else if (too_large(tok[k])) range = 1;
            else val[k] = strtod(tok[k], NULL);
        }
        if (!syntax && !range) {
            double nyq = 500.0 / ts_ms;
            in = in_range(val[1], -1000, 0, 1000);          /* offset */
            range |= in == 0; amb |= in < 0;
            in = in_range(val[2], 0, 0, 1000);              /* amplitude */
            range |= in == 0; amb |= in < 0;
            for (k = 3; k < (size_t)ntok; k += 1) {
                if (k == 5) {
                    in = in_range(val[5], 0, 1, 1000);      /* T in (0, 1000] */
                } else {
                    in = in_range(val[k], 0, 1, 500);       /* f, f1 in (0, 500] */
                    if (in == 1) {
                        in = in_range(val[k], 0, 1, nyq);
                        if (fabs(val[k] - nyq) <= 1e-4 * nyq)
                            in = -1;                        /* float rounding decides */
                    }
                }
                range |= in == 0; amb |= in < 0;
            }
        }
    }
    if (syntax) r.code = 2;
    else if (range) r.code = 3;
    else if ((!strcmp(r.cmd, "V") || !strcmp(r.cmd, "SP") || !strcmp(r.cmd, "POS") || !strcmp(r.cmd, "SINE"))
             && fault_latched) r.code = 5;
    else r.code = REF_OK;
    r.ambiguous = amb && !syntax;
    return r;
}

/* ---- line generators ------------------------------------------------------- */
static const char *SEEDS[] = {
    "ID", "PING", "STOP", "CLR", "ZERO", "V 5", "V -3.25", "V 12", "V 0", "V +.5", "V -0",
    "SP 10", "SP -4.5", "SP 0.001", "TS 50", "TS 1", "TS 1000", "WD 500", "WD 50", "WD 5000",
    "STREAM 1", "STREAM 0", "PI 0.53 0.157 conditional", "PI 1 0.2 backcalc 0.1",
    "PI 2.5 0 none", "PI 0.9 0.15 none", "  V   7.5  ", "TS 0020", "V 999.999", "SP 1000",
    "PI 1000 1000 backcalc 1000", "V 11.9999",
    "POS 90", "POS -1000000", "PP 2.3 0.9 0.157 1", "PP 1000 0 1000 1000", "PC 2.5 15 2", "PC 1 1000 0", "PC 2.5 15 2 1", "PC 1 20 0 0.5",
    "SINE 6 2 1", "SINE 0 1 0.1 9 30", "SINE -1000 1000 10", "SINE 6 2 10 0.1 1000",
};
static const char *WEIRD_NUMBERS[] = {
    "", ".", "-", "+", "1e3", "1E-3", "inf", "-inf", "nan", "NaN", "0x1F", "1.2.3", "--1",
    "+-2", "9999999999", "999999999", "0.0000000001", "1000", "1000.0001", "-1000.0001",
    "-0", "00000000000000000001", "0", "1", "-1", "5000", "5001", "49", "50", "2", "3.5",
    "1,5", "\xef\xbc\x91", "0.", ".0", "12345678901234567890", "4294967296", "-2147483649", "1e",
    "1.", "+.", "-.5", "\t5", "5\r", "5 5",
};
static const char *VOCAB[] = {
    "ID", "PING", "STOP", "CLR", "ZERO", "V", "SP", "TS", "WD", "STREAM", "PI", "none",
    "POS", "PP", "PC", "SINE",
    "conditional", "backcalc", "v", "id", "Ping", "PIN", "STREAMS", "1", "0", "-1", "2.5",
    ".", "12", "500", "50", "x", "", "  ",
};

static size_t gen_random_bytes(unsigned char *out, size_t max)
{
    size_t n = below(90), k;
    if (n > max) n = max;
    for (k = 0; k < n; k++) {
        unsigned char c = (unsigned char)below(256);
        out[k] = c == '\n' ? ' ' : c;
    }
    return n;
}

static size_t gen_random_printable(unsigned char *out, size_t max)
{
    static const char alphabet[] = "VSPITDWRECLZOGNMvspi0123456789 .-+e";
    size_t n = below(70), k;
    if (n > max) n = max;
    for (k = 0; k < n; k++)
        out[k] = (unsigned char)alphabet[below((uint32_t)(sizeof alphabet - 1))];
    return n;
}

static size_t gen_vocab(unsigned char *out, size_t max)
{
    size_t n = 0;
    int ntok = 1 + (int)below(6);
    for (int t = 0; t < ntok; t++) {
        const char *w = below(3) ? VOCAB[below(sizeof VOCAB / sizeof VOCAB[0])]
                                 : WEIRD_NUMBERS[below(sizeof WEIRD_NUMBERS / sizeof WEIRD_NUMBERS[0])];
        size_t wl = strlen(w);
        if (n + wl + 1 >= max) break;
        if (t) out[n++] = ' ';
        memcpy(out + n, w, wl);
        n += wl;
    }
    return n;
}

static size_t mutate(unsigned char *out, size_t max)
{
    const char *seed = SEEDS[below(sizeof SEEDS / sizeof SEEDS[0])];
    size_t n = strlen(seed), rounds = below(4);   /* 0: the seed itself, valid */
    memcpy(out, seed, n);
    for (size_t r = 0; r < rounds; r++) {
        size_t pos = n ? below((uint32_t)n) : 0;
        switch (below(9)) {
        case 0: if (n) out[pos] ^= (unsigned char)(1u << below(8)); break;          /* bit flip */
        case 1: if (n) out[pos] = (unsigned char)below(256); break;                   /* byte */
        case 2: if (n + 1 < max) { memmove(out + pos + 1, out + pos, n - pos);      /* insert */
                    out[pos] = (unsigned char)" .-+e0123456789\t\r\x00\x7f\x80xVP"[below(22)]; n++; } break;
        case 3: if (n) { memmove(out + pos, out + pos + 1, n - pos - 1); n--; } break; /* delete */
        case 4: n = pos; break;                                                        /* truncate */
        case 5: {                                                                     /* weird number */
            const char *w = WEIRD_NUMBERS[below(sizeof WEIRD_NUMBERS / sizeof WEIRD_NUMBERS[0])];
            unsigned char *sp = memchr(out, ' ', n);
            size_t start = sp ? (size_t)(sp - out) + 1 : n, wl = strlen(w);
            if (start + wl + 1 < max) { if (!sp) out[n++] = ' ', start = n; memcpy(out + start, w, wl); n = start + wl; }
            break; }
        case 6: if (2 * n + 1 < max) { out[n] = ' '; memcpy(out + n + 1, out, n); n = 2 * n + 1; } break; /* repeat */
        case 7: if (n + 1 < max) { out[n++] = ' '; } break;                            /* trailing space */
        default: {                                                                     /* overlong */
            size_t target = 60 + below(80);
            while (n < target && n < max) out[n++] = (unsigned char)(below(2) ? ' ' : '0' + below(10));
            break; }
        }
    }
    for (size_t k = 0; k < n; k++)
        if (out[k] == '\n')
            out[k] = '\r';
    return n;
}

/* ---- the run ---------------------------------------------------------------- */
static void fail(const char *what, const unsigned char *line, size_t len, const char *reply,
                 const ref_t *r, long index)
{
    fprintf(stderr, "fuzz_parser: FAILED (%s) on line %ld: \"", what, index);
    for (size_t k = 0; k < len; k++)
        fprintf(stderr, line[k] >= 0x20 && line[k] < 0x7f ? "%c" : "\\x%02x", line[k]);
    fprintf(stderr, "\" -> reply \"%s\"; reference code %d%s\n", reply ? reply : "(none)",
            r->code, r->ambiguous ? " (ambiguous)" : "");
    exit(1);
}

int main(int argc, char **argv)
{
    static const lk_config_t cfg = {12000, 400, 360, "MC33926"};
    long lines = argc > 1 ? atol(argv[1]) : 200000;
    unsigned long seed = argc > 2 ? strtoul(argv[2], NULL, 10) : 1;
    long stats[8] = {0}, blank = 0, ok = 0, ambiguous = 0, kinds[4] = {0};
    lk_dev_t dev, before;
    lk_line_t lb;
    unsigned char line[300];
    char reply[LK_REPLY_MAX];
    uint32_t raw = 0;
    clock_t c0 = clock();

    rng_state = 0x9E3779B97F4A7C15ULL ^ seed;
    if (lines < 1) {
        fprintf(stderr, "usage: fuzz_parser [LINES [SEED]]\n");
        return 2;
    }
    lk_dev_init(&dev, &cfg);
    lk_line_init(&lb);

    for (long li = 0; li < lines; li++) {
        size_t len;
        int kind = (int)below(4);
        ref_t r;
        int replies = 0;
        kinds[kind]++;
        switch (kind) {
        case 0: len = gen_random_bytes(line, sizeof line - 2); break;
        case 1: len = gen_random_printable(line, sizeof line - 2); break;
        case 2: len = gen_vocab(line, sizeof line - 2); break;
        default: len = mutate(line, sizeof line - 2); break;
        }
        if (below(8) == 0 && len + 1 < sizeof line)
            line[len++] = '\r';               /* "\r\n" terminator */

        /* the device lives on between lines: ticks with random inputs */
        {
            int ticks = (int)below(4) == 0 ? (int)below(80) : 0;
            for (int t = 0; t < ticks; t++) {
                lk_sample_t s;
                raw += below(3) - 1;
                lk_dev_tick(&dev, raw, (int32_t)below(3000), below(200) == 0, &s);
            }
        }

        /* the reference sees the line as the assembler will: one trailing '\r' dropped */
        {
            size_t rl = len;
            if (rl > 0 && line[rl - 1] == '\r')
                rl--;
            r = reference(line, rl, dev.fault != LK_FAULT_NONE, dev.ts_ms);
        }

        memcpy(&before, &dev, sizeof dev);
        for (size_t k = 0; k <= len; k++) {
            uint8_t b = k < len ? line[k] : (uint8_t)'\n';
            uint8_t res = lk_line_feed(&lb, b);
            reply[0] = '\0';
            if (res == LK_LINE_READY) {
                if (lk_dev_line(&dev, lb.buf, lb.line_len, reply, sizeof reply))
                    replies++;
                else
                    reply[0] = '\0';
            } else if (res == LK_LINE_TOOLONG) {
                lk_dev_toolong(&dev, reply, sizeof reply);
                replies++;
            }
            if (k < len && res != LK_LINE_NONE)
                fail("a reply before the end of the line", line, len, reply, &r, li);
        }

        if (r.code == REF_BLANK) {
            if (replies != 0)
                fail("a blank line got a reply", line, len, reply, &r, li);
            if (memcmp(&before, &dev, sizeof dev) != 0)
                fail("a blank line changed the state", line, len, reply, &r, li);
            blank++;
            continue;
        }
        if (replies != 1)
            fail("not exactly one reply", line, len, reply, &r, li);
        if (strncmp(reply, "ERR ", 4) == 0) {
            int code = atoi(reply + 4);
            if (memcmp(&before, &dev, sizeof dev) != 0)
                fail("an ERR reply changed the device state", line, len, reply, &r, li);
            if (r.code == REF_OK && !(r.ambiguous && code == 3))
                fail("a valid line got ERR", line, len, reply, &r, li);
            if (r.code != REF_OK && code != r.code && !(r.ambiguous && code == 3))
                fail("wrong ERR code", line, len, reply, &r, li);
            if (code >= 1 && code <= 5)
                stats[code]++;
            ambiguous += r.ambiguous;
        } else if (strncmp(reply, "OK ", 3) == 0) {
            size_t cl = strlen(r.cmd);
            if (r.code != REF_OK && !(r.ambiguous && r.code == 3))
                fail("a malformed line got OK", line, len, reply, &r, li);
            if (strncmp(reply + 3, r.cmd, cl) != 0 || (reply[3 + cl] != ' ' && reply[3 + cl] != '\0'))
                fail("OK names another command", line, len, reply, &r, li);
            if (!strcmp(r.cmd, "V")) {
                double v = r.value > 12 ? 12 : r.value < -12 ? -12 : r.value;
                long mv = atol(reply + 5);
                if (fabs((double)mv - v * 1000.0) > 15.0 + 1e-6 || dev.mode != LK_MODE_OPEN)
                    fail("V applied the wrong voltage", line, len, reply, &r, li);
            } else if (!strcmp(r.cmd, "SP")) {
                if (fabs(atof(reply + 6) - r.value * 1000.0) > 1.0 || dev.mode != LK_MODE_CLOSED)
                    fail("SP reported the wrong setpoint", line, len, reply, &r, li);
            } else if (!strcmp(r.cmd, "TS") || !strcmp(r.cmd, "WD") || !strcmp(r.cmd, "STREAM")) {
                if (atol(reply + 4 + cl) != (long)r.value)
                    fail("wrong value in the reply", line, len, reply, &r, li);
            }
            ok++;
            ambiguous += r.ambiguous;
        } else {
            fail("the reply is neither OK nor ERR", line, len, reply, &r, li);
        }
    }
    printf("fuzz_parser: %ld lines (random bytes %ld, random text %ld, token soup %ld, mutated %ld; "
           "seed %lu) in %.2f s: %ld OK, %ld blank, ERR 1: %ld, ERR 2: %ld, ERR 3: %ld, ERR 4: %ld, "
           "ERR 5: %ld (%ld near a float limit); no crash, every malformed line got its ERR and "
           "changed nothing\n",
           lines, kinds[0], kinds[1], kinds[2], kinds[3], seed,
           (double)(clock() - c0) / CLOCKS_PER_SEC, ok, blank, stats[1], stats[2], stats[3],
           stats[4], stats[5], ambiguous);
    return 0;
}
