/* motor.c - see motor.h for the model (paper Eqs. 1-5). */
#include "motor.h"

#include <math.h>
#include <stdio.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/*
 * Exact discretisation of dx/dt = A x + b u over h (zero-order hold), for the
 * base model's A. For a 2x2 matrix, with m = trace/2 and (A - m I)^2 = disc I
 * (Cayley-Hamilton):
 *   e^(A h) = e^(m h) [cosh(s h) I + sinh(s h)/s (A - m I)],  s = sqrt(disc)
 * (cos/sin for disc < 0, the series for disc ~ 0).
 * d[] = {phi11, phi12, phi21, phi22, gv1, gv2, gt1, gt2, e^(-R h/L)}.
 */
static void discretise(const hil_params_t *p, double h, double d[9])
{
    double a = -p->Ra / p->La, b = -p->Ks / p->La;   /* row 1 of A, Eq. (1) */
    double c = p->Ks / p->J, dd = -p->B / p->J;      /* row 2 of A, Eqs. (2)-(5) */
    double mid = 0.5 * (a + dd), half = 0.5 * (a - dd);
    double disc = half * half + b * c;
    double C, S;
    if (disc > 1e-9 * mid * mid) {
        double s = sqrt(disc), e1 = exp((mid + s) * h), e2 = exp((mid - s) * h);
        C = 0.5 * (e1 + e2);
        S = 0.5 * (e1 - e2) / s;
    } else if (disc < -1e-9 * mid * mid) {
        double w = sqrt(-disc), em = exp(mid * h);
        C = em * cos(w * h);
        S = em * sin(w * h) / w;
    } else {
        double em = exp(mid * h);
        C = em * (1.0 + disc * h * h / 2.0);
        S = em * h * (1.0 + disc * h * h / 6.0);
    }
    d[0] = C + S * (a - mid);
    d[1] = S * b;
    d[2] = S * c;
    d[3] = C + S * (dd - mid);
    /* M = A^-1 (Phi - I), A^-1 = [[dd, -b], [-c, a]] / det */
    {
        double det = a * dd - b * c;
        double q11 = d[0] - 1.0, q12 = d[1], q21 = d[2], q22 = d[3] - 1.0;
        double m11 = (dd * q11 - b * q21) / det, m12 = (dd * q12 - b * q22) / det;
        double m21 = (-c * q11 + a * q21) / det, m22 = (-c * q12 + a * q22) / det;
        d[4] = m11 / p->La;   /* times b_v = [1/L, 0] */
        d[5] = m21 / p->La;
        d[6] = m12 / p->J;    /* times b_t = [0, 1/J] */
        d[7] = m22 / p->J;
    }
    d[8] = exp(-p->Ra * h / p->La);
}

int hil_motor_init(hil_motor_t *m, const hil_params_t *p, double h, char *err, int errlen)
{
    struct { const char *name; double v; int zero_ok; } chk[] = {
        {"Ra", p->Ra, 0}, {"La", p->La, 0}, {"Ks", p->Ks, 0}, {"J", p->J, 0},
        {"B", p->B, 1}, {"Tc", p->Tc, 1}, {"vsup", p->v_supply, 0},
    };
    for (unsigned k = 0; k < sizeof chk / sizeof chk[0]; k++) {
        if (!isfinite(chk[k].v) || chk[k].v < 0 || (!chk[k].zero_ok && chk[k].v == 0)) {
            snprintf(err, (size_t)errlen, "--%s must be %s, got %g", chk[k].name,
                     chk[k].zero_ok ? ">= 0" : "> 0", chk[k].v);
            return -1;
        }
    }
    if (p->cpr <= 0) {
        snprintf(err, (size_t)errlen, "--cpr must be > 0, got %d", p->cpr);
        return -1;
    }
    if (!(h > 0 && h <= 1e-3)) {
        snprintf(err, (size_t)errlen, "the step must be in (0, 1 ms], got %g s", h);
        return -1;
    }
    m->p = *p;
    m->h = h;
    m->i = m->w = m->theta = 0.0;
    m->stuck = 1;
    discretise(p, h, m->d);
    return 0;
}

/*
 * The shaft is at rest at the start of a sub-step of hs [s] (Eq. 2 with the
 * Coulomb torque holding it). While |K_s i| stays within T_c only the current
 * moves, exactly: i -> i_inf + (i - i_inf) e^(-R hs/L), i_inf = U/R (Eq. 1,
 * e = 0). If the drive torque reaches T_c inside the sub-step, the instant it
 * does is solved for and the shaft moves for the rest of it. Returns 1 if the
 * shaft is still stuck at the end.
 */
static int from_rest(const hil_params_t *p, double *i, double *w, double *dtheta, double v, double hs)
{
    double i_inf, i_end, drive, sgn, tau = 0.0, hm, T, d[9], i_new, w_new;
    double ii = *i;
    *w = 0.0;
    *dtheta = 0.0;
    if (hs <= 0.0)
        return 1;
    i_inf = v / p->Ra;
    i_end = i_inf + (ii - i_inf) * exp(-p->Ra * hs / p->La);
    drive = p->Ks * i_end;
    if (-p->Tc <= drive && drive <= p->Tc) {
        *i = i_end;
        return 1;
    }
    sgn = drive > 0.0 ? 1.0 : -1.0;
    if (sgn * p->Ks * ii < p->Tc && ii != i_inf) {
        double ratio = (sgn * p->Tc / p->Ks - i_inf) / (ii - i_inf);
        if (ratio > 0.0 && ratio < 1.0) {
            tau = -p->La / p->Ra * log(ratio);   /* breakaway instant */
            if (tau > hs)
                tau = hs;
        }
        ii = sgn * p->Tc / p->Ks;
    }
    hm = hs - tau;
    if (hm <= 0.0) {
        *i = ii;
        return 1;
    }
    discretise(p, hm, d);
    T = -sgn * p->Tc;
    i_new = d[0] * ii + d[4] * v + d[6] * T;
    w_new = d[2] * ii + d[5] * v + d[7] * T;
    if (w_new * sgn <= 0.0) {
        *i = i_end;
        return 1;
    }
    *i = i_new;
    *w = w_new;
    *dtheta = 0.5 * w_new * hm;
    return 0;
}

void hil_motor_step(hil_motor_t *m, double v)
{
    const hil_params_t *p = &m->p;
    double h = m->h;
    if (v > p->v_supply)
        v = p->v_supply;
    else if (v < -p->v_supply)
        v = -p->v_supply;

    if (m->stuck) {
        double dth;
        m->stuck = from_rest(p, &m->i, &m->w, &dth, v, h);
        m->theta += dth;
    } else {
        const double *d = m->d;
        double sgn = m->w > 0.0 ? 1.0 : -1.0;
        double T = -sgn * p->Tc;   /* Coulomb torque opposes the motion [N m], Eq. (2) */
        double i_new = d[0] * m->i + d[1] * m->w + d[4] * v + d[6] * T;
        double w_new = d[2] * m->i + d[3] * m->w + d[5] * v + d[7] * T;
        if (w_new * sgn <= 0.0) {
            /* omega reaches zero inside the step, at about tau: stop there, then
             * stick or break away (maybe the other way) for the rest of the step */
            double tau = h * m->w / (m->w - w_new), dc[9], i_c, dth;
            discretise(p, tau, dc);
            i_c = dc[0] * m->i + dc[1] * m->w + dc[4] * v + dc[6] * T;
            m->theta += 0.5 * m->w * tau;
            m->i = i_c;
            m->stuck = from_rest(p, &m->i, &m->w, &dth, v, h - tau);
            m->theta += dth;
        } else {
            m->theta += 0.5 * (m->w + w_new) * h;   /* trapezoidal angle */
            m->i = i_new;
            m->w = w_new;
        }
    }
}

long hil_motor_counts(const hil_motor_t *m)
{
    /* as labkit.sim.counts_from_angle */
    return (long)floor(m->theta * (double)m->p.cpr / (2.0 * M_PI) + 1e-9);
}
