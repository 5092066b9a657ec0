/*
 * pi_stdin.c - the firmware's PI (labkit_motor/src/lk_pi.c, single precision
 * as on the AVR) driven line by line from stdin, so tests/test_firmware.py can
 * compare it with labkit.controller.PID on the same error sequence.
 *
 *   init KC TI MODE TT UMIN UMAX   MODE: none|conditional|backcalc; TT 0 = Ti
 *   gains KC TI MODE TT            retune, keeping the integral
 *   bumpless U0 E                  set I so that the next output is U0
 *   step SP Y TS                   one update; prints "U P I_USED U_UNSAT INTEGRAL"
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "lk_pi.h"

static int mode_of(const char *s)
{
    if (!strcmp(s, "none")) return LK_AW_NONE;
    if (!strcmp(s, "conditional")) return LK_AW_CONDITIONAL;
    if (!strcmp(s, "backcalc")) return LK_AW_BACKCALC;
    fprintf(stderr, "pi_stdin: unknown mode '%s'\n", s);
    exit(2);
}

int main(void)
{
    lk_pi_t pi;
    char line[256], mode[32];
    double a, b, c, d, e, f;
    int have = 0;
    lk_pi_init(&pi, 1, 0, LK_AW_NONE, 0, -12, 12);
    while (fgets(line, sizeof line, stdin)) {
        if (sscanf(line, "init %lf %lf %31s %lf %lf %lf", &a, &b, mode, &c, &d, &e) == 6) {
            lk_pi_init(&pi, (lk_real)a, (lk_real)b, (uint8_t)mode_of(mode), (lk_real)c,
                       (lk_real)d, (lk_real)e);
            have = 1;
        } else if (sscanf(line, "gains %lf %lf %31s %lf", &a, &b, mode, &c) == 4) {
            lk_pi_set_gains(&pi, (lk_real)a, (lk_real)b, (uint8_t)mode_of(mode), (lk_real)c);
        } else if (sscanf(line, "bumpless %lf %lf", &a, &b) == 2) {
            lk_pi_bumpless(&pi, (lk_real)a, (lk_real)b);
        } else if (have && sscanf(line, "step %lf %lf %lf", &a, &b, &f) == 3) {
            lk_real u = lk_pi_update(&pi, (lk_real)a, (lk_real)b, (lk_real)f);
            printf("%.9g %.9g %.9g %.9g %.9g\n", (double)u, (double)pi.p, (double)pi.i_used,
                   (double)pi.u_unsat, (double)pi.integral);
        } else {
            fprintf(stderr, "pi_stdin: cannot read '%s'\n", line);
            return 2;
        }
        fflush(stdout);
    }
    return 0;
}
