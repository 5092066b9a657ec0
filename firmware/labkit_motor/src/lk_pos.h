/*
 * lk_pos.h - the on-board position loop (POS, PP, PC; firmware/PROTOCOL.md,
 * "On-board position loop"). The same algorithm as
 * labkit.control.position.PositionController on the host (tested against it by
 * tests/test_firmware.py). Each sample period Ts [s], with the setpoint r and
 * the encoder count c [counts], k = 2 pi / cpr [rad/count]:
 *
 *   inside = db > 0 and |r - c| <= db            (the dead band [counts])
 *   inside: u = 0, integral(s) cleared           (no integral action at rest)
 *
 *   pid (PP kp ti td db):   e = (r - c) k [rad], theta = c k
 *     P = kp e;  D = -kp td (theta - theta_prev) / Ts   (0 on the first update)
 *     u_unsat = P + I + D;  u = clamp(u_unsat, umin, umax)
 *     I += kp Ts e / ti  unless the output saturates in the error's direction
 *        (conditional integration; ti = 0: no integral)
 *
 *   cascade (PC kp wmax db [ff], inner gains from PI):
 *     w_sp = clamp(kp (r - c) k + ff (r - r_prev) k / Ts, -wmax, wmax)   [rad/s]
 *            (ff: velocity feedforward from the setpoint's own change, 0..1; 0 on the first update)
 *     y = (c - c_prev) k / Ts                     (0 on the first update)
 *     u = lk_pi_update(speed PI, w_sp, y, Ts)     (lesson 04's PI, its anti-windup mode)
 */
#ifndef LK_POS_H
#define LK_POS_H

#include <stdint.h>
#include "lk_port.h"
#include "lk_pi.h"

#ifdef __cplusplus
extern "C" {
#endif

enum { LK_POS_PID = 0, LK_POS_CASCADE = 1 };

typedef struct {
    uint8_t structure;   /* LK_POS_* */
    lk_real kp;          /* pid: [V/rad]; cascade: [(rad/s)/rad] */
    lk_real ti;          /* pid: integral time [s], 0 = none */
    lk_real td;          /* pid: derivative time [s] */
    lk_real wmax;        /* cascade: speed setpoint limit [rad/s] */
    lk_real ff;          /* cascade: velocity feedforward gain, 0..1 */
    int32_t sp_prev;     /* cascade: last setpoint [counts] */
    int32_t db;          /* dead band [counts], 0 = none */
    lk_real integral;    /* pid: I [V] for the next update */
    lk_real theta_prev;  /* pid: last angle [rad] */
    uint8_t have_prev;   /* pid: theta_prev is valid */
    int32_t c_prev;      /* cascade: last count */
    uint8_t have_c;      /* cascade: c_prev is valid */
    uint8_t inside;      /* the last update was inside the dead band */
    lk_real w_sp;        /* cascade: last speed setpoint [rad/s] */
} lk_pos_t;

/** Boot state: pid, all gains 0 (POS alone then gives 0 V, as SP before PI). */
void lk_pos_init(lk_pos_t *p);

/** PID gains kp [V/rad], ti [s] (0: none), td [s], dead band db [counts]; the structure becomes pid. */
void lk_pos_set_pid(lk_pos_t *p, lk_real kp, lk_real ti, lk_real td, int32_t db);

/** Cascade gains kp [1/s], wmax [rad/s], db [counts], feedforward ff (0..1); the inner loop uses the speed PI's gains. */
void lk_pos_set_cascade(lk_pos_t *p, lk_real kp, lk_real wmax, int32_t db, lk_real ff);

/** Forget the integral and the previous samples (entering position mode). */
void lk_pos_reset(lk_pos_t *p, lk_pi_t *speed);

/**
 * One period: setpoint sp and count c [counts], k [rad/count], ts [s]; limits
 * [V]. The cascade runs speed (its gains, integral, anti-windup). Returns u [V].
 */
lk_real lk_pos_update(lk_pos_t *p, lk_pi_t *speed, int32_t sp, int32_t c, lk_real k, lk_real ts,
                      lk_real umin, lk_real umax);

#ifdef __cplusplus
}
#endif
#endif
