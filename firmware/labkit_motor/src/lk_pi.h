/*
 * lk_pi.h - the on-board PI controller with anti-windup (protocol v1, "On-board PI").
 *
 * The same algorithm as labkit.controller.PID on the host (tested against it by
 * tests/test_firmware.py). Each controller period Ts [s]:
 *
 *   e = sp - y                         sp, y [rad/s]
 *   P = Kc e                           Kc [V/(rad/s)]
 *   u_unsat = P + I
 *   u = clamp(u_unsat, umin, umax)     [V], the supply
 *
 * then the integral term for the next period, Ki = Kc Ts / Ti (Ti = 0: none):
 *
 *   none:        I += Ki e
 *   conditional: I += Ki e unless (u_unsat > umax and e > 0) or (u_unsat < umin and e < 0)
 *                (the paper's fix, Fig. 6b)
 *   backcalc:    I += Ki e + (Ts / Tt) (u - u_unsat)     Tt [s], default Ti
 *
 * The gains come from the IMC rule (paper Eq. 7) on the host.
 */
#ifndef LK_PI_H
#define LK_PI_H

#include <stdint.h>
#include "lk_port.h"

#ifdef __cplusplus
extern "C" {
#endif

enum { LK_AW_NONE = 0, LK_AW_CONDITIONAL = 1, LK_AW_BACKCALC = 2 };

typedef struct {
    lk_real kc;      /* controller gain  [V/(rad/s)] */
    lk_real ti;      /* integral time  [s]; 0 = no integral action */
    lk_real tt;      /* back-calculation tracking time  [s] (> 0) */
    uint8_t mode;    /* LK_AW_* */
    lk_real umin;    /* output limits  [V] */
    lk_real umax;
    lk_real integral;  /* I  [V], used by the next update */
    /* last update, for inspection */
    lk_real p;       /* P  [V] */
    lk_real i_used;  /* the I that was summed into the output  [V] */
    lk_real u_unsat; /* P + I  [V] */
    lk_real u;       /* clamped output  [V] */
} lk_pi_t;

/** Gains kc [V/(rad/s)], ti [s] (0: P only), mode LK_AW_*, tt [s] (<= 0: use ti); limits [V]. */
void lk_pi_init(lk_pi_t *pi, lk_real kc, lk_real ti, uint8_t mode, lk_real tt,
                lk_real umin, lk_real umax);

/** Change the gains and mode, keeping the integral (as PID.tunings on the host). */
void lk_pi_set_gains(lk_pi_t *pi, lk_real kc, lk_real ti, uint8_t mode, lk_real tt);

/** One period: setpoint sp and measurement y [rad/s], period ts [s]; returns u [V]. */
lk_real lk_pi_update(lk_pi_t *pi, lk_real sp, lk_real y, lk_real ts);

/**
 * Bumpless start: set the integral so that an update with this error e
 * [rad/s] outputs u0 [V] (clamped to the limits). No-op without integral action.
 */
void lk_pi_bumpless(lk_pi_t *pi, lk_real u0, lk_real e);

#ifdef __cplusplus
}
#endif
#endif
