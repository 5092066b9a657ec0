/* lk_pi.c - see lk_pi.h for the algorithm. */
#include "lk_pi.h"

void lk_pi_set_gains(lk_pi_t *pi, lk_real kc, lk_real ti, uint8_t mode, lk_real tt)
{
    pi->kc = kc;
    pi->ti = ti;
    pi->mode = mode;
    pi->tt = tt > 0 ? tt : ti;   /* Tt defaults to Ti */
    if (ti <= 0)
        pi->integral = 0;        /* no integral action: I stays 0 */
}

void lk_pi_init(lk_pi_t *pi, lk_real kc, lk_real ti, uint8_t mode, lk_real tt,
                lk_real umin, lk_real umax)
{
    pi->umin = umin;
    pi->umax = umax;
    pi->integral = 0;
    pi->p = pi->i_used = pi->u_unsat = pi->u = 0;
    lk_pi_set_gains(pi, kc, ti, mode, tt);
}

lk_real lk_pi_update(lk_pi_t *pi, lk_real sp, lk_real y, lk_real ts)
{
    lk_real e = sp - y;
    lk_real p = pi->kc * e;
    lk_real i = pi->integral;
    lk_real u_unsat = p + i;
    lk_real u = u_unsat;
    if (u > pi->umax)
        u = pi->umax;
    else if (u < pi->umin)
        u = pi->umin;
    if (pi->ti > 0) {
        lk_real ki = pi->kc * ts / pi->ti;
        switch (pi->mode) {
        case LK_AW_CONDITIONAL:
            if (!((u_unsat > pi->umax && e > 0) || (u_unsat < pi->umin && e < 0)))
                pi->integral = i + ki * e;
            break;
        case LK_AW_BACKCALC:
            pi->integral = i + ki * e + (ts / pi->tt) * (u - u_unsat);
            break;
        default: /* LK_AW_NONE */
            pi->integral = i + ki * e;
            break;
        }
    }
    pi->p = p;
    pi->i_used = i;
    pi->u_unsat = u_unsat;
    pi->u = u;
    return u;
}

void lk_pi_bumpless(lk_pi_t *pi, lk_real u0, lk_real e)
{
    if (u0 > pi->umax)
        u0 = pi->umax;
    else if (u0 < pi->umin)
        u0 = pi->umin;
    if (pi->ti > 0)
        pi->integral = u0 - pi->kc * e;
}
