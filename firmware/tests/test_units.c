/*
 * test_units.c - host unit tests of the portable firmware core
 * (labkit_motor/src: line assembly, parser, PI, device state machine).
 *
 * Time is injected: the tests call lk_dev_tick() once per simulated
 * millisecond, so there are no sleeps. Exit status 0 when every check passes;
 * each failure prints file:line and the expression.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

#include "lk_dev.h"
#include "lk_line.h"
#include "lk_parse.h"
#include "lk_pi.h"
#include "lk_pos.h"

static int failures, checks;

#define CHECK(cond)                                                             \
    do {                                                                        \
        checks++;                                                               \
        if (!(cond)) {                                                          \
            failures++;                                                         \
            fprintf(stderr, "%s:%d: FAILED: %s\n", __FILE__, __LINE__, #cond);  \
        }                                                                       \
    } while (0)

#define CHECK_STR(got, want)                                                    \
    do {                                                                        \
        checks++;                                                               \
        if (strcmp((got), (want)) != 0) {                                       \
            failures++;                                                         \
            fprintf(stderr, "%s:%d: FAILED: got \"%s\", want \"%s\"\n",         \
                    __FILE__, __LINE__, (got), (want));                         \
        }                                                                       \
    } while (0)

#define CHECK_NEAR(got, want, tol)                                              \
    do {                                                                        \
        double g_ = (got), w_ = (want);                                         \
        checks++;                                                               \
        if (!(fabs(g_ - w_) <= (tol))) {                                        \
            failures++;                                                         \
            fprintf(stderr, "%s:%d: FAILED: %s = %.9g, want %.9g +/- %g\n",     \
                    __FILE__, __LINE__, #got, g_, w_, (double)(tol));           \
        }                                                                       \
    } while (0)

static const lk_config_t CFG = {12000, 400, 360, "MC33926"};
static char reply[LK_REPLY_MAX];

/* Send a line to the device; returns the reply ("" when none). */
static const char *send(lk_dev_t *d, const char *line)
{
    reply[0] = '\0';
    if (!lk_dev_line(d, line, (uint8_t)strlen(line), reply, sizeof reply))
        reply[0] = '\0';
    return reply;
}

/* Advance n ticks with constant inputs; returns the number of sample lines. */
static int run(lk_dev_t *d, int n, uint32_t counts, int32_t i_mA, uint8_t nsf_low,
               lk_sample_t *last, int *faults)
{
    int samples = 0;
    for (int k = 0; k < n; k++) {
        lk_sample_t s;
        uint8_t f = lk_dev_tick(d, counts, i_mA, nsf_low, &s);
        if (f & LK_TICK_SAMPLE) {
            samples++;
            if (last)
                *last = s;
        }
        if ((f & LK_TICK_FAULT) && faults)
            (*faults)++;
    }
    return samples;
}

/* ---- line assembly ------------------------------------------------------- */
static uint8_t feed_str(lk_line_t *lb, const char *s, size_t n)
{
    uint8_t r = LK_LINE_NONE;
    for (size_t k = 0; k < n; k++)
        r = lk_line_feed(lb, (uint8_t)s[k]);
    return r;
}

static void test_line(void)
{
    lk_line_t lb;
    char buf[300];
    lk_line_init(&lb);
    CHECK(feed_str(&lb, "PING\n", 5) == LK_LINE_READY);
    CHECK_STR(lb.buf, "PING");
    CHECK(lb.line_len == 4);
    CHECK(feed_str(&lb, "V 5\r\n", 5) == LK_LINE_READY);
    CHECK_STR(lb.buf, "V 5");
    CHECK(feed_str(&lb, "\n", 1) == LK_LINE_READY && lb.line_len == 0);
    /* 63 characters fit, with "\n" or "\r\n" */
    memset(buf, 'A', 63);
    buf[63] = '\n';
    CHECK(feed_str(&lb, buf, 64) == LK_LINE_READY && lb.line_len == 63);
    buf[63] = '\r';
    buf[64] = '\n';
    CHECK(feed_str(&lb, buf, 65) == LK_LINE_READY && lb.line_len == 63);
    /* 64 characters do not */
    memset(buf, 'A', 64);
    buf[64] = '\n';
    CHECK(feed_str(&lb, buf, 65) == LK_LINE_TOOLONG);
    /* a long line is reported once, at its '\n', and the next line is fine */
    memset(buf, 'B', 250);
    buf[250] = '\n';
    {
        int toolong = 0, ready = 0;
        for (int k = 0; k < 251; k++) {
            uint8_t r = lk_line_feed(&lb, (uint8_t)buf[k]);
            toolong += r == LK_LINE_TOOLONG;
            ready += r == LK_LINE_READY;
        }
        CHECK(toolong == 1 && ready == 0);
    }
    CHECK(feed_str(&lb, "ID\n", 3) == LK_LINE_READY);
    CHECK_STR(lb.buf, "ID");
    /* a '\r' inside a line stays (the parser rejects it) */
    CHECK(feed_str(&lb, "V\r5\n", 4) == LK_LINE_READY && lb.line_len == 3);
}

/* ---- parser ---------------------------------------------------------------- */
static uint8_t parse(const char *s, lk_cmd_t *c)
{
    return lk_parse(s, (uint8_t)strlen(s), c);
}

static void test_numbers(void)
{
    static const struct { const char *s; double v; } good[] = {
        {"V 5", 5}, {"V -5", -5}, {"V +5", 5}, {"V 5.", 5}, {"V .5", 0.5}, {"V -.25", -0.25},
        {"V 0", 0}, {"V -0", 0}, {"V 007.50", 7.5}, {"V 0.05", 0.05}, {"V 1.05", 1.05},
        {"V 123456789", 123456789}, {"V 000000000000001", 1}, {"V 3.14159265358979", 3.14159265},
        {"V 999999999.99", 999999999.99},
    };
    static const char *bad_num[] = {
        "V .", "V -", "V +", "V 1e3", "V 1E3", "V inf", "V nan", "V 0x10", "V 1.2.3", "V --1",
        "V +-1", "V 1-", "V 5v", "V ,5", "V 1,5", "V ..5", "V 5..",
    };
    lk_cmd_t c;
    for (size_t k = 0; k < sizeof good / sizeof good[0]; k++) {
        CHECK(parse(good[k].s, &c) == LK_E_OK);
        CHECK_NEAR(c.x, good[k].v, 1e-6 * fabs(good[k].v) + 1e-7);
    }
    for (size_t k = 0; k < sizeof bad_num / sizeof bad_num[0]; k++) {
        CHECK(parse(bad_num[k], &c) == LK_E_NUM);
        CHECK(lk_err_code(c.err) == 2);
    }
    CHECK(parse("V 1000000000", &c) == LK_E_HUGE && lk_err_code(c.err) == 3);
    CHECK(parse("V -0001000000000.5", &c) == LK_E_HUGE);
    /* integers */
    CHECK(parse("TS 20", &c) == LK_E_OK && c.n == 20);
    CHECK(parse("TS +0020", &c) == LK_E_OK && c.n == 20);
    CHECK(parse("TS 20.0", &c) == LK_E_INT && lk_err_code(c.err) == 2);
    CHECK(parse("TS 20.", &c) == LK_E_INT);
    CHECK(parse("TS x", &c) == LK_E_NUM);
    CHECK(parse("TS 99999999999", &c) == LK_E_HUGE);
    CHECK(parse("TS 99999999999.5", &c) == LK_E_INT);
    CHECK(parse("TS 0", &c) == LK_E_TS && lk_err_code(c.err) == 3);
    CHECK(parse("TS 1001", &c) == LK_E_TS);
    CHECK(parse("TS 1", &c) == LK_E_OK && parse("TS 1000", &c) == LK_E_OK);
    CHECK(parse("WD 49", &c) == LK_E_WD && parse("WD 5001", &c) == LK_E_WD);
    CHECK(parse("WD 50", &c) == LK_E_OK && parse("WD 5000", &c) == LK_E_OK);
    CHECK(parse("STREAM 2", &c) == LK_E_STREAM && parse("STREAM -1", &c) == LK_E_STREAM);
    CHECK(parse("STREAM -0", &c) == LK_E_OK && c.n == 0);
}

static void test_commands(void)
{
    lk_cmd_t c;
    CHECK(parse("", &c) == LK_E_OK && c.kind == LK_CMD_NONE);
    CHECK(parse("    ", &c) == LK_E_OK && c.kind == LK_CMD_NONE);
    CHECK(parse("ID", &c) == LK_E_OK && c.kind == LK_CMD_ID);
    CHECK(parse("  PING  ", &c) == LK_E_OK && c.kind == LK_CMD_PING);
    CHECK(parse("ID 1", &c) == LK_E_ARGC);
    CHECK(parse("V", &c) == LK_E_ARGC && parse("V 1 2", &c) == LK_E_ARGC);
    CHECK(parse("id", &c) == LK_E_UNKNOWN && lk_err_code(c.err) == 1);
    CHECK(parse("VV 1", &c) == LK_E_UNKNOWN);
    CHECK(parse("V\t5", &c) == LK_E_CHAR && lk_err_code(c.err) == 1);
    CHECK(parse("V 5\r", &c) == LK_E_CHAR);
    {
        const char with_nul[] = "V 5\0 7";
        CHECK(lk_parse(with_nul, 6, &c) == LK_E_CHAR);
    }
    CHECK(parse("V \xff", &c) == LK_E_CHAR);
    CHECK(parse("SP 12.5", &c) == LK_E_OK && c.kind == LK_CMD_SP);
    CHECK_NEAR(c.x, 12.5, 1e-6);
    CHECK(parse("SP 1000.5", &c) == LK_E_SP && parse("SP -1000.5", &c) == LK_E_SP);
    /* PI */
    CHECK(parse("PI 0.53 0.157 conditional", &c) == LK_E_OK && c.kind == LK_CMD_PI);
    CHECK_NEAR(c.kc, 0.53, 1e-7);
    CHECK_NEAR(c.ti, 0.157, 1e-7);
    CHECK(c.mode == LK_AW_CONDITIONAL && c.tt == 0);
    CHECK(parse("PI 1 0.2 backcalc 0.05", &c) == LK_E_OK && c.mode == LK_AW_BACKCALC);
    CHECK_NEAR(c.tt, 0.05, 1e-8);
    CHECK(parse("PI 1 0 none", &c) == LK_E_OK && c.mode == LK_AW_NONE && c.ti == 0);
    CHECK(parse("PI 1 0.2", &c) == LK_E_ARGC);
    CHECK(parse("PI 1 0.2 none 1 2", &c) == LK_E_ARGC);
    CHECK(parse("PI 1 0.2 back-calculation", &c) == LK_E_MODE);
    CHECK(parse("PI 1 0.2 NONE", &c) == LK_E_MODE);
    CHECK(parse("PI 0 0.2 none", &c) == LK_E_KC);
    CHECK(parse("PI -1 0.2 none", &c) == LK_E_KC);
    CHECK(parse("PI 1001 0.2 none", &c) == LK_E_KC);
    CHECK(parse("PI 1 -0.2 none", &c) == LK_E_TI);
    CHECK(parse("PI 1 0.2 backcalc 0", &c) == LK_E_TT);
    /* syntax errors (2) win over range errors (3) anywhere in the line */
    CHECK(parse("PI 5000 0.2 bogus", &c) == LK_E_MODE);
    CHECK(parse("PI 99999999999 0.2 bogus", &c) == LK_E_MODE);
    CHECK(parse("PI 99999999999 x none", &c) == LK_E_NUM);
    CHECK(parse("PI 99999999999 0.2 none", &c) == LK_E_HUGE);
    /* too many tokens */
    CHECK(parse("PI 1 1 none 1 1 1 1 1 1 1 1", &c) == LK_E_ARGC);
}

/* ---- PI ---------------------------------------------------------------------- */
static void test_pi(void)
{
    lk_pi_t pi;
    /* the example of labkit.controller.PID's docstring */
    lk_pi_init(&pi, 0.9f, 0.15f, LK_AW_CONDITIONAL, 0, -12, 12);
    CHECK_NEAR(lk_pi_update(&pi, 10, 0, 0.05f), 9.0, 1e-5);
    CHECK_NEAR(pi.integral, 3.0, 1e-5);
    /* saturation: conditional stops integrating, none keeps going, backcalc tracks */
    {
        lk_pi_t c, n, b;
        lk_pi_init(&c, 2, 0.1f, LK_AW_CONDITIONAL, 0, -12, 12);
        lk_pi_init(&n, 2, 0.1f, LK_AW_NONE, 0, -12, 12);
        lk_pi_init(&b, 2, 0.1f, LK_AW_BACKCALC, 0, -12, 12);
        for (int k = 0; k < 20; k++) {
            lk_pi_update(&c, 20, 0, 0.05f);
            lk_pi_update(&n, 20, 0, 0.05f);
            lk_pi_update(&b, 20, 0, 0.05f);
        }
        /* P = 40 > 12: saturated from the start */
        CHECK_NEAR(c.integral, 0.0, 1e-6);
        CHECK_NEAR(n.integral, 20 * 2 * 0.05 / 0.1 * 20, 1e-3);  /* Ki e per period */
        CHECK(c.u == 12 && n.u == 12 && b.u == 12);
        /* backcalc: I += Ki e + Ts/Tt (u - u_unsat) settles where the two cancel:
         * 20 + 0.5 (12 - 40 - I) = 0 -> I = 12 */
        CHECK_NEAR(b.integral, 12.0, 0.05);
    }
    /* no integral action */
    lk_pi_init(&pi, 1, 0, LK_AW_NONE, 0, -12, 12);
    for (int k = 0; k < 10; k++)
        lk_pi_update(&pi, 5, 1, 0.05f);
    CHECK(pi.integral == 0 && pi.u == 4);
    /* bumpless: the next output equals u0 */
    lk_pi_init(&pi, 0.5f, 0.2f, LK_AW_CONDITIONAL, 0, -12, 12);
    lk_pi_bumpless(&pi, 6.0f, 3.0f);
    CHECK_NEAR(lk_pi_update(&pi, 8, 5, 0.05f), 6.0, 1e-6);
    /* retuning keeps the integral */
    lk_pi_set_gains(&pi, 1.0f, 0.3f, LK_AW_BACKCALC, 0);
    CHECK(pi.integral != 0 && pi.tt == pi.ti);
}

/* ---- device --------------------------------------------------------------- */
static void test_dev_commands(void)
{
    lk_dev_t d;
    lk_dev_init(&d, &CFG);
    CHECK_STR(send(&d, "ID"), "OK ID labkit-motor 1.1.0 drv=MC33926 cpr=360 vsup=12000 ts=50 wd=500");
    CHECK_STR(send(&d, "PING"), "OK PING");
    CHECK_STR(send(&d, ""), "");                       /* blank: no reply */
    CHECK_STR(send(&d, "V 6"), "OK V 6000");
    CHECK(lk_dev_pwm(&d) == 200);
    CHECK_STR(send(&d, "V -3"), "OK V -3000");
    CHECK(lk_dev_pwm(&d) == -100);
    CHECK_STR(send(&d, "V 5"), "OK V 5010");           /* 400 steps: 30 mV resolution */
    CHECK_STR(send(&d, "V 99"), "OK V 12000");         /* clamped to the supply */
    CHECK_STR(send(&d, "V -99.5"), "OK V -12000");
    CHECK(lk_dev_pwm(&d) == -400);
    CHECK_STR(send(&d, "STOP"), "OK STOP");
    CHECK(lk_dev_pwm(&d) == 0 && d.mode == LK_MODE_OPEN);
    CHECK_STR(send(&d, "TS 20"), "OK TS 20");
    CHECK_STR(send(&d, "WD 1000"), "OK WD 1000");
    CHECK_STR(send(&d, "ID"), "OK ID labkit-motor 1.1.0 drv=MC33926 cpr=360 vsup=12000 ts=20 wd=1000");
    CHECK_STR(send(&d, "STREAM 1"), "OK STREAM 1");
    CHECK_STR(send(&d, "STREAM 0"), "OK STREAM 0");
    CHECK_STR(send(&d, "PI 0.5 0.15 backcalc"), "OK PI");
    CHECK_STR(send(&d, "SP 10.25"), "OK SP 10250");
    CHECK(d.mode == LK_MODE_CLOSED);
    CHECK_STR(send(&d, "SP -0.0004"), "OK SP 0");
    CHECK_STR(send(&d, "ZERO"), "OK ZERO");
    CHECK_STR(send(&d, "CLR"), "OK CLR");
    CHECK_STR(send(&d, "bogus"), "ERR 1 unknown command");
    CHECK_STR(send(&d, "V abc"), "ERR 2 bad number");
    CHECK_STR(send(&d, "TS 0"), "ERR 3 TS must be 1..1000 ms");
    CHECK_STR(send(&d, "V"), "ERR 2 wrong argument count");
    {
        char toolong[LK_REPLY_MAX];
        lk_dev_toolong(&d, toolong, sizeof toolong);
        CHECK_STR(toolong, "ERR 4 line too long");
    }
}

static void test_bad_lines_change_nothing(void)
{
    static const char *bad[] = {
        "V", "V 1 2", "V x", "V 1e3", "SP 2000", "SP", "TS 0", "TS 5.5", "WD 10", "STREAM 3",
        "PI 1 1", "PI 1 1 bogus", "PI 0 1 none", "PI 1 1 none 0", "v 5", "V\t5", "V 5\r",
        "HELLO", "V 99999999999", "ID x", "STOP now", "ZERO 0", "CLR 1", "PING PING",
    };
    lk_dev_t d, before;
    lk_dev_init(&d, &CFG);
    send(&d, "V 4.5");
    send(&d, "STREAM 1");
    run(&d, 7, 123, 400, 0, NULL, NULL);
    for (size_t k = 0; k < sizeof bad / sizeof bad[0]; k++) {
        memcpy(&before, &d, sizeof d);
        send(&d, bad[k]);
        CHECK(strncmp(reply, "ERR ", 4) == 0);
        CHECK(memcmp(&before, &d, sizeof d) == 0);
    }
}

static void test_watchdog(void)
{
    lk_dev_t d;
    lk_sample_t s;
    int faults = 0;
    lk_dev_init(&d, &CFG);
    /* not armed before the first command: no fault however long */
    run(&d, 3000, 0, 0, 0, NULL, &faults);
    CHECK(faults == 0 && d.fault == LK_FAULT_NONE);
    send(&d, "V 8");
    CHECK(lk_dev_pwm(&d) > 0);
    /* fires exactly WD ms after the last OK line, once */
    run(&d, 499, 0, 0, 0, NULL, &faults);
    CHECK(faults == 0 && lk_dev_pwm(&d) > 0);
    run(&d, 1, 0, 0, 0, NULL, &faults);
    CHECK(faults == 1 && d.fault == LK_FAULT_WATCHDOG && lk_dev_pwm(&d) == 0);
    run(&d, 5000, 0, 0, 0, NULL, &faults);
    CHECK(faults == 1);
    /* bad lines do not feed it; while latched V and SP are refused */
    CHECK_STR(send(&d, "V 3"), "ERR 5 fault latched, send CLR");
    CHECK_STR(send(&d, "SP 3"), "ERR 5 fault latched, send CLR");
    CHECK(lk_dev_pwm(&d) == 0);
    CHECK_STR(send(&d, "STREAM 1"), "OK STREAM 1");
    run(&d, 50, 0, 0, 0, &s, NULL);
    CHECK(s.fault == LK_FAULT_WATCHDOG);
    CHECK_STR(send(&d, "CLR"), "OK CLR");
    CHECK(lk_dev_pwm(&d) == 0);                        /* stays at 0 V after CLR */
    CHECK_STR(send(&d, "V 3"), "OK V 3000");
    /* any OK line feeds it; an ERR line does not */
    for (int k = 0; k < 10; k++) {
        run(&d, 400, 0, 0, 0, NULL, &faults);
        send(&d, "PING");
    }
    CHECK(faults == 1 && lk_dev_pwm(&d) == 100);
    run(&d, 400, 0, 0, 0, NULL, &faults);
    send(&d, "PONG");
    run(&d, 100, 0, 0, 0, NULL, &faults);
    CHECK(faults == 2 && lk_dev_pwm(&d) == 0);
    /* configurable */
    send(&d, "CLR");
    send(&d, "WD 50");
    send(&d, "V 1");
    run(&d, 49, 0, 0, 0, NULL, &faults);
    CHECK(faults == 2);
    run(&d, 1, 0, 0, 0, NULL, &faults);
    CHECK(faults == 3);
}

static void test_driver_fault(void)
{
    lk_dev_t d;
    lk_sample_t s;
    int faults = 0;
    lk_dev_init(&d, &CFG);
    send(&d, "WD 5000");
    send(&d, "PI 0.5 0.15 conditional");
    send(&d, "SP 10");
    run(&d, 150, 0, 0, 0, NULL, NULL);   /* bumpless from 0 V, then the PI acts */
    CHECK(d.mode == LK_MODE_CLOSED && lk_dev_pwm(&d) > 0);
    /* one low tick is a glitch; two latch */
    run(&d, 1, 0, 0, 1, NULL, &faults);
    run(&d, 1, 0, 0, 0, NULL, &faults);
    CHECK(faults == 0 && d.fault == LK_FAULT_NONE);
    run(&d, 2, 0, 0, 1, NULL, &faults);
    CHECK(faults == 1 && d.fault == LK_FAULT_DRIVER && lk_dev_pwm(&d) == 0);
    CHECK(d.mode == LK_MODE_OPEN);
    run(&d, 100, 0, 0, 1, NULL, &faults);
    CHECK(faults == 1);
    CHECK_STR(send(&d, "SP 10"), "ERR 5 fault latched, send CLR");
    /* CLR while nSF is still low: latches again */
    send(&d, "CLR");
    run(&d, 2, 0, 0, 1, NULL, &faults);
    CHECK(faults == 2);
    send(&d, "CLR");
    run(&d, 10, 0, 0, 0, NULL, &faults);
    CHECK(faults == 2 && d.fault == LK_FAULT_NONE);
    /* a driver fault overrides a latched watchdog fault */
    send(&d, "WD 50");
    send(&d, "STREAM 1");
    run(&d, 60, 0, 0, 0, NULL, &faults);
    CHECK(faults == 3 && d.fault == LK_FAULT_WATCHDOG);
    run(&d, 100, 0, 0, 1, &s, &faults);
    CHECK(faults == 4 && d.fault == LK_FAULT_DRIVER && s.fault == LK_FAULT_DRIVER);
}

static void test_sampling(void)
{
    lk_dev_t d;
    lk_sample_t s;
    lk_dev_init(&d, &CFG);
    send(&d, "WD 5000");
    /* no samples unless streaming */
    CHECK(run(&d, 200, 0, 0, 0, NULL, NULL) == 0);
    send(&d, "STREAM 1");
    CHECK(run(&d, 1000, 0, 0, 0, &s, NULL) == 20);     /* TS 50 ms */
    CHECK(s.seq == 19);
    send(&d, "TS 10");
    run(&d, 1, 0, 0, 0, NULL, NULL);                    /* re-anchors the period */
    CHECK(run(&d, 100, 0, 0, 0, &s, NULL) == 10);
    CHECK(s.seq == 29 && s.t_ms == 200 + 1000 + 1 + 100);
    /* sample fields */
    send(&d, "V -6");
    run(&d, 10, (uint32_t)-250, 1234, 0, &s, NULL);
    CHECK(s.counts == -250 && s.u_mV == -6000 && s.i_mA == -1234 && s.sp_mrad_s == 0 && s.fault == 0);
    {
        char line[LK_REPLY_MAX];
        lk_format_sample(&s, line, sizeof line);
        CHECK(strncmp(line, "D 30 ", 5) == 0);
        CHECK(strstr(line, " -250 -6000 -1234 0 0") != NULL);
        s.seq = 4294967295u;
        s.t_ms = 4294967295u;
        s.counts = -2147483647 - 1;
        s.u_mV = -12000;
        s.i_mA = -9999;
        s.sp_mrad_s = -1000000;
        s.fault = 2;
        lk_format_sample(&s, line, sizeof line);
        CHECK_STR(line, "D 4294967295 4294967295 -2147483648 -12000 -9999 -1000000 2");
        lk_format_fault(LK_FAULT_WATCHDOG, line, sizeof line);
        CHECK_STR(line, "F 1 watchdog");
        lk_format_fault(LK_FAULT_DRIVER, line, sizeof line);
        CHECK_STR(line, "F 2 driver");
        lk_format_banner(line, sizeof line);
        CHECK_STR(line, "# labkit-motor 1.1.0 ready");
    }
}

static void test_speed_and_zero(void)
{
    lk_dev_t d;
    lk_sample_t s;
    uint32_t raw = 4294967000u;   /* the raw counter wraps during the test */
    int samples = 0;
    lk_dev_init(&d, &CFG);
    send(&d, "WD 5000");
    send(&d, "TS 50");
    send(&d, "STREAM 1");
    /* 36 counts per 50 ms = 0.1 rev / 0.05 s = 4 pi rad/s */
    for (int k = 0; k < 2000; k++) {
        if (k == 1000) {
            send(&d, "ZERO");
            CHECK(d.counts != 0);
        }
        if (k % 50 == 0)
            raw += 36;
        if (lk_dev_tick(&d, raw, 0, 0, &s) & LK_TICK_SAMPLE) {
            samples++;
            CHECK_NEAR(d.y, 4 * M_PI, 1e-4);   /* also no spike at the re-zeroing */
        }
        if (k == 1000)
            CHECK(d.counts == 0 && s.counts == 0);
    }
    CHECK(samples == 39);
    CHECK(d.counts == 19 * 36);
}

/* A first-order plant (the paper's FOPDT with td = 0, Eq. 6), stepped at 1 kHz:
 * the on-board PI must bring the speed to the setpoint, and bumpless switching
 * must not jump the voltage. */
static void test_closed_loop(void)
{
    const double K = 1.8, tau = 0.15;   /* [(rad/s)/V], [s]: the lab's motor */
    lk_dev_t d;
    lk_sample_t s;
    double w = 0, theta = 0;
    lk_dev_init(&d, &CFG);
    send(&d, "WD 5000");
    send(&d, "STREAM 1");
    send(&d, "V 4");
    for (int k = 0; k < 2000; k++) {
        double u = lk_dev_pwm_mV(&d, lk_dev_pwm(&d)) / 1000.0;
        w += 1e-3 / tau * (K * u - w);
        theta += w * 1e-3;
        lk_dev_tick(&d, (uint32_t)(int32_t)floor(theta * 360 / (2 * M_PI)), 0, 0, &s);
    }
    /* IMC (Eq. 7) with tau_cl = tau: Kc = 1/K, Ti = tau */
    send(&d, "PI 0.5556 0.15 conditional");
    send(&d, "SP 12");
    {
        int first = 1, k;
        for (k = 0; k < 4000; k++) {
            double u = lk_dev_pwm_mV(&d, lk_dev_pwm(&d)) / 1000.0;
            uint8_t f;
            w += 1e-3 / tau * (K * u - w);
            theta += w * 1e-3;
            f = lk_dev_tick(&d, (uint32_t)(int32_t)floor(theta * 360 / (2 * M_PI)), 0, 0, &s);
            if ((f & LK_TICK_SAMPLE) && first) {
                CHECK(s.u_mV == 3990);         /* bumpless: the present (quantised) 4 V */
                CHECK(s.sp_mrad_s == 12000);
                first = 0;
            }
        }
        CHECK_NEAR(w, 12.0, 0.3);
        CHECK_NEAR(d.u, 12.0 / K, 0.3);
    }
}


/* ---- protocol 1.1: position loop and sine excitation ---------------------- */
static void test_position_commands(void)
{
    lk_dev_t d;
    lk_cmd_t c;
    lk_dev_init(&d, &CFG);
    CHECK_STR(send(&d, "PP 2.3 0.9 0.157 1"), "OK PP");
    CHECK(d.pos.structure == LK_POS_PID && d.pos.db == 1);
    CHECK_NEAR(d.pos.kp, 2.3, 1e-6);
    CHECK_NEAR(d.pos.td, 0.157, 1e-6);
    CHECK_STR(send(&d, "PC 2.5 15 2"), "OK PC");
    CHECK(d.pos.structure == LK_POS_CASCADE && d.pos.db == 2);
    CHECK_NEAR(d.pos.wmax, 15, 1e-6);
    CHECK_STR(send(&d, "POS 90"), "OK POS 90");
    CHECK(d.mode == LK_MODE_POS && d.pos_sp == 90);
    CHECK_STR(send(&d, "POS -1000000"), "OK POS -1000000");
    /* errors change nothing */
    CHECK_STR(send(&d, "POS 1000001"), "ERR 3 POS must be -1000000..1000000 counts");
    CHECK_STR(send(&d, "POS 1.5"), "ERR 2 not an integer");
    CHECK_STR(send(&d, "PP 0 1 1 1"), "ERR 3 kp must be > 0 and <= 1000");
    CHECK_STR(send(&d, "PP 1 -1 1 1"), "ERR 3 ti must be 0..1000 s");
    CHECK_STR(send(&d, "PP 1 1 1001 1"), "ERR 3 td must be 0..1000 s");
    CHECK_STR(send(&d, "PP 1 1 1 1.5"), "ERR 2 not an integer");
    CHECK_STR(send(&d, "PP 1 1 x 1001"), "ERR 2 bad number");    /* syntax before range */
    CHECK_STR(send(&d, "PP 1 1 1 1001"), "ERR 3 db must be 0..1000 counts");
    CHECK_STR(send(&d, "PP 1 1 1"), "ERR 2 wrong argument count");
    CHECK_STR(send(&d, "PC 1 0 1"), "ERR 3 wmax must be > 0 and <= 1000 rad/s");
    CHECK_STR(send(&d, "PC 1 1"), "ERR 2 wrong argument count");
    CHECK_STR(send(&d, "PC 1 1 1 1.5"), "ERR 3 ff must be 0..1");
    CHECK_STR(send(&d, "PC 1 1 1 1 1"), "ERR 2 wrong argument count");
    CHECK(d.pos.structure == LK_POS_CASCADE && d.pos.db == 2 && d.pos_sp == -1000000 && d.pos.ff == 0);
    CHECK_STR(send(&d, "PC 2.5 15 2 1"), "OK PC");
    CHECK(d.pos.ff == 1);
    CHECK(lk_parse("SINE 6 2 1", 10, &c) == LK_E_OK && c.kind == LK_CMD_SINE);
    CHECK_STR(send(&d, "SINE 6 2 10.5"), "ERR 3 f must be <= 500/TS Hz (Nyquist)");
    CHECK_STR(send(&d, "SINE 6 2 0"), "ERR 3 f must be > 0 and <= 500 Hz");
    CHECK_STR(send(&d, "SINE 6 -1 1"), "ERR 3 offset must be -1000..1000 V, amplitude 0..1000 V");
    CHECK_STR(send(&d, "SINE 6 1 1 2"), "ERR 2 wrong argument count");
    CHECK_STR(send(&d, "SINE 6 1 1 2 0"), "ERR 3 T must be > 0 and <= 1000 s");
    CHECK(d.mode == LK_MODE_POS);
    CHECK_STR(send(&d, "SINE 6 2 10"), "OK SINE");               /* exactly Nyquist at 50 ms */
    CHECK(d.mode == LK_MODE_SINE);
    CHECK_STR(send(&d, "TS 20"), "OK TS 20");
    CHECK_STR(send(&d, "SINE 6 2 25 1 4"), "OK SINE");           /* 25 Hz at 20 ms */
    /* a latched fault refuses the actuating commands */
    d.fault = LK_FAULT_WATCHDOG;
    CHECK_STR(send(&d, "POS 5"), "ERR 5 fault latched, send CLR");
    CHECK_STR(send(&d, "SINE 1 1 1"), "ERR 5 fault latched, send CLR");
    CHECK_STR(send(&d, "PP 1 1 1 1"), "OK PP");                   /* gains are not actuation */
}

static void test_position_loop(void)
{
    /* lk_pos on its own: the pid arithmetic, the dead band and the cascade's limit */
    lk_pos_t p;
    lk_pi_t pi;
    const lk_real k = (lk_real)(2 * M_PI / 360);
    lk_pos_init(&p);
    lk_pi_init(&pi, 0.5f, 0.157f, LK_AW_CONDITIONAL, 0, -12, 12);
    lk_pos_set_pid(&p, 2.0f, 1.0f, 0.1f, 0);
    /* first update: P only (no derivative history), 10 counts short */
    CHECK_NEAR(lk_pos_update(&p, &pi, 10, 0, k, 0.05f, -12, 12), 2.0 * 10 * (2 * M_PI / 360), 1e-5);
    CHECK_NEAR(p.integral, 2.0 * 0.05 / 1.0 * 10 * (2 * M_PI / 360), 1e-6);
    /* second: moved 4 counts: D = -kp td (4 k) / Ts */
    {
        double e = 6 * (2 * M_PI / 360), D = -2.0 * 0.1 * 4 * (2 * M_PI / 360) / 0.05;
        double want = 2.0 * e + 2.0 * 0.05 * 10 * (2 * M_PI / 360) + D;
        CHECK_NEAR(lk_pos_update(&p, &pi, 10, 4, k, 0.05f, -12, 12), want, 1e-5);
    }
    /* saturated in the error's direction: the integral stops */
    {
        lk_real before;
        lk_pos_update(&p, &pi, 100000, 4, k, 0.05f, -12, 12);
        before = p.integral;
        CHECK(lk_pos_update(&p, &pi, 100000, 4, k, 0.05f, -12, 12) == 12);
        CHECK(p.integral == before);
    }
    /* inside the dead band: 0 V and the integral cleared */
    lk_pos_set_pid(&p, 2.0f, 1.0f, 0.1f, 2);
    CHECK(lk_pos_update(&p, &pi, 6, 4, k, 0.05f, -12, 12) == 0 && p.integral == 0 && p.inside);
    CHECK(lk_pos_update(&p, &pi, 7, 4, k, 0.05f, -12, 12) != 0 && !p.inside);
    /* cascade: the speed setpoint is limited, the inner PI acts on it */
    lk_pos_set_cascade(&p, 3.0f, 5.0f, 0, 0);
    lk_pos_reset(&p, &pi);
    lk_pos_update(&p, &pi, 360, 0, k, 0.05f, -12, 12);
    CHECK_NEAR(p.w_sp, 5.0, 1e-6);                       /* 3 * 2 pi = 18.8 rad/s, limited */
    CHECK_NEAR(pi.u, 0.5 * 5.0, 1e-5);                   /* y = 0 on the first update */
    lk_pos_set_cascade(&p, 3.0f, 5.0f, 1, 0);
    CHECK(lk_pos_update(&p, &pi, 1, 0, k, 0.05f, -12, 12) == 0 && pi.integral == 0);
    /* feedforward: the setpoint moving 2 counts a period adds 2 k / Ts to the speed setpoint */
    lk_pos_set_cascade(&p, 3.0f, 50.0f, 0, 1.0f);
    lk_pos_reset(&p, &pi);
    lk_pos_update(&p, &pi, 10, 0, k, 0.05f, -12, 12);
    CHECK_NEAR(p.w_sp, 3.0 * 10 * (2 * M_PI / 360), 1e-5);          /* none on the first update */
    lk_pos_update(&p, &pi, 12, 0, k, 0.05f, -12, 12);
    CHECK_NEAR(p.w_sp, 3.0 * 12 * (2 * M_PI / 360) + 2 * (2 * M_PI / 360) / 0.05, 1e-5);
}

static void test_position_and_sine_on_the_device(void)
{
    const double K = 1.8, tau = 0.15, Tc_V = 0.3;  /* [(rad/s)/V], [s], friction threshold [V] */
    lk_dev_t d;
    lk_sample_t s;
    double w = 0, theta = 0;
    int k, n = 0;
    double u_sum = 0, u_prev_phase = 0;
    lk_dev_init(&d, &CFG);
    send(&d, "WD 5000");
    send(&d, "STREAM 1");
    send(&d, "PC 2.3 20 0");
    send(&d, "PI 0.55 0.15 conditional");
    send(&d, "POS 90");
    for (k = 0; k < 4000; k++) {
        double u = lk_dev_pwm_mV(&d, lk_dev_pwm(&d)) / 1000.0;
        double drive = fabs(u) > Tc_V ? u - (u > 0 ? Tc_V : -Tc_V) : 0;
        w += 1e-3 / tau * (K * drive - w);
        if (drive == 0 && fabs(w) < 0.05)
            w = 0;
        theta += w * 1e-3;
        if (lk_dev_tick(&d, (uint32_t)(int32_t)floor(theta * 360 / (2 * M_PI)), 0, 0, &s) & LK_TICK_SAMPLE)
            n++;
    }
    /* 79 samples: the first tick after boot starts the period */
    CHECK(n == 79 && s.seq == 78 && s.sp_mrad_s == 90000);   /* the position setpoint, x 1000 */
    CHECK(labs((long)d.counts - 90) <= 1);               /* 90 degrees within one count */
    /* the sine: u = off + amp sin(2 pi f k Ts) at each sample, the frequency in the sample line */
    send(&d, "SINE 6 2 1");
    CHECK(d.mode == LK_MODE_SINE && lk_dev_pwm_mV(&d, d.pwm) == 6000);
    for (k = 0; k < 1000; k++) {
        if (lk_dev_tick(&d, 0, 0, 0, &s) & LK_TICK_SAMPLE) {
            double ph = 2 * M_PI * 1.0 * (double)(s.seq - 78) * 0.05;
            CHECK_NEAR(s.u_mV, 6000 + 2000 * sin(ph), 31);   /* one PWM step: 30 mV */
            CHECK(s.sp_mrad_s == 1000);
            u_sum += s.u_mV;
            u_prev_phase = ph;
        }
    }
    CHECK_NEAR(u_sum / 20, 6000, 31);                    /* whole periods average to the offset */
    (void)u_prev_phase;
    /* a chirp from 1 to 5 Hz over 2 s: the reported frequency ramps, then stays at 5 Hz */
    send(&d, "SINE 0 1 1 5 2");
    {
        int32_t f_prev = 0, last = 0;
        for (k = 0; k < 3000; k++)
            if (lk_dev_tick(&d, 0, 0, 0, &s) & LK_TICK_SAMPLE) {
                CHECK(s.sp_mrad_s >= f_prev);
                f_prev = s.sp_mrad_s;
                last = s.sp_mrad_s;
            }
        CHECK(last == 5000);
    }
    send(&d, "STOP");
    CHECK(d.mode == LK_MODE_OPEN && d.u == 0);
}

int main(void)
{
    test_line();
    test_numbers();
    test_commands();
    test_pi();
    test_dev_commands();
    test_bad_lines_change_nothing();
    test_watchdog();
    test_driver_fault();
    test_sampling();
    test_speed_and_zero();
    test_closed_loop();
    test_position_commands();
    test_position_loop();
    test_position_and_sine_on_the_device();
    printf("test_units: %d checks, %d failed\n", checks, failures);
    return failures ? 1 : 0;
}
