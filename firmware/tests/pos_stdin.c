/*
 * pos_stdin.c - the firmware's position loop (labkit_motor/src/lk_pos.c with
 * lk_pi.c, single precision as on the AVR) driven line by line from stdin, so
 * tests/test_firmware.py can compare it with
 * labkit.control.position.PositionController on the same count sequences.
 *
 *   pid KP TI TD DB                       PID on the angle (resets the state)
 *   cascade KP WMAX DB KC TI MODE FF      P position around the speed PI (resets)
 *   step SP COUNTS TS                     one update; prints "U INTEGRAL INSIDE W_SP"
 *                                         (INTEGRAL: the pid's, or the speed PI's)
 * Limits +/-12 V, 360 counts per revolution.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "lk_pos.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

static int mode_of(const char *s)
{
    if (!strcmp(s, "none")) return LK_AW_NONE;
    if (!strcmp(s, "conditional")) return LK_AW_CONDITIONAL;
    if (!strcmp(s, "backcalc")) return LK_AW_BACKCALC;
    fprintf(stderr, "pos_stdin: unknown mode '%s'\n", s);
    exit(2);
}

int main(void)
{
    lk_pos_t p;
    lk_pi_t pi;
    char line[256], mode[32];
    double a, b, c, d, e, ff;
    long n, cnt;
    const lk_real k = (lk_real)(2 * M_PI / 360);
    int have = 0;
    lk_pos_init(&p);
    lk_pi_init(&pi, 1, 0, LK_AW_NONE, 0, -12, 12);
    while (fgets(line, sizeof line, stdin)) {
        if (sscanf(line, "pid %lf %lf %lf %ld", &a, &b, &c, &n) == 4) {
            lk_pos_set_pid(&p, (lk_real)a, (lk_real)b, (lk_real)c, (int32_t)n);
            lk_pos_reset(&p, &pi);
            have = 1;
        } else if (sscanf(line, "cascade %lf %lf %ld %lf %lf %31s %lf", &a, &b, &n, &d, &e, mode, &ff) == 7) {
            lk_pi_init(&pi, (lk_real)d, (lk_real)e, (uint8_t)mode_of(mode), 0, -12, 12);
            lk_pos_set_cascade(&p, (lk_real)a, (lk_real)b, (int32_t)n, (lk_real)ff);
            lk_pos_reset(&p, &pi);
            have = 1;
        } else if (have && sscanf(line, "step %lf %ld %lf", &a, &cnt, &c) == 3) {
            lk_real u = lk_pos_update(&p, &pi, (int32_t)a, (int32_t)cnt, k, (lk_real)c, -12, 12);
            printf("%.9g %.9g %d %.9g\n", (double)u,
                   (double)(p.structure == LK_POS_PID ? p.integral : pi.integral), p.inside, (double)p.w_sp);
        } else {
            fprintf(stderr, "pos_stdin: cannot read '%s'\n", line);
            return 2;
        }
        fflush(stdout);
    }
    return 0;
}
