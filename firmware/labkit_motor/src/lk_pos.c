/* lk_pos.c - see lk_pos.h for the algorithm. */
#include "lk_pos.h"

void lk_pos_init(lk_pos_t *p)
{
    p->structure = LK_POS_PID;
    p->kp = 0;
    p->ti = 0;
    p->td = 0;
    p->wmax = 0;
    p->ff = 0;
    p->sp_prev = 0;
    p->db = 0;
    p->integral = 0;
    p->theta_prev = 0;
    p->have_prev = 0;
    p->c_prev = 0;
    p->have_c = 0;
    p->inside = 0;
    p->w_sp = 0;
}

void lk_pos_set_pid(lk_pos_t *p, lk_real kp, lk_real ti, lk_real td, int32_t db)
{
    p->structure = LK_POS_PID;
    p->kp = kp;
    p->ti = ti;
    p->td = td;
    p->db = db;
    if (ti <= 0)
        p->integral = 0;
}

void lk_pos_set_cascade(lk_pos_t *p, lk_real kp, lk_real wmax, int32_t db, lk_real ff)
{
    p->structure = LK_POS_CASCADE;
    p->kp = kp;
    p->wmax = wmax;
    p->ff = ff;
    p->db = db;
}

void lk_pos_reset(lk_pos_t *p, lk_pi_t *speed)
{
    p->integral = 0;
    p->have_prev = 0;
    p->have_c = 0;
    p->inside = 0;
    p->w_sp = 0;
    speed->integral = 0;
}

lk_real lk_pos_update(lk_pos_t *p, lk_pi_t *speed, int32_t sp, int32_t c, lk_real k, lk_real ts,
                      lk_real umin, lk_real umax)
{
    int32_t err = sp - c;
    int32_t c_prev = p->have_c ? p->c_prev : c;
    int32_t sp_prev = p->have_c ? p->sp_prev : sp;
    p->c_prev = c;
    p->sp_prev = sp;
    p->have_c = 1;
    p->inside = p->db > 0 && (err <= p->db && err >= -p->db);
    if (p->inside) {
        p->integral = 0;          /* no integral at rest, and 0 V */
        p->have_prev = 0;
        speed->integral = 0;
        p->w_sp = 0;
        return 0;
    }
    if (p->structure == LK_POS_PID) {
        lk_real e = (lk_real)err * k;
        lk_real theta = (lk_real)c * k;
        lk_real P = p->kp * e;
        lk_real D = 0;
        lk_real i = p->integral;
        lk_real u_unsat, u;
        if (p->td > 0 && p->have_prev)
            D = -p->kp * p->td * (theta - p->theta_prev) / ts;
        u_unsat = P + i + D;
        u = u_unsat;
        if (u > umax)
            u = umax;
        else if (u < umin)
            u = umin;
        if (p->ti > 0 && !((u_unsat > umax && e > 0) || (u_unsat < umin && e < 0)))
            p->integral = i + p->kp * ts / p->ti * e;
        p->theta_prev = theta;
        p->have_prev = 1;
        return u;
    } else {
        lk_real w = p->kp * (lk_real)err * k + p->ff * (lk_real)(sp - sp_prev) * k / ts;
        lk_real y = (lk_real)(c - c_prev) * k / ts;
        if (w > p->wmax)
            w = p->wmax;
        else if (w < -p->wmax)
            w = -p->wmax;
        p->w_sp = w;
        return lk_pi_update(speed, w, y, ts);
    }
}
