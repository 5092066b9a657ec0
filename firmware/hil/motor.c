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
 * d[] = {phi11, phi12, phi21, phi22, gv1, gv2, gt1, gt2, e^(-R h/L)}; J the inertia that moves.
 */
static void discretise(const hil_params_t *p, double J, double h, double d[9])
{
    double a = -p->Ra / p->La, b = -p->Ks / p->La;   /* row 1 of A, Eq. (1) */
    double c = p->Ks / J, dd = -p->B / J;            /* row 2 of A, Eqs. (2)-(5) */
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
        d[6] = m12 / J;       /* times b_t = [0, 1/J] */
        d[7] = m22 / J;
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
    if (!isfinite(p->gap) || p->gap < 0 || p->gap > 0.35) {
        snprintf(err, (size_t)errlen, "--backlash must be 0..0.35 rad, got %g", p->gap);
        return -1;
    }
    if (!isfinite(p->load_share) || p->load_share < 0 || p->load_share > 0.99) {
        snprintf(err, (size_t)errlen, "--load-share must be 0..0.99, got %g", p->load_share);
        return -1;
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
    m->wl = m->delta = 0.0;
    m->contact = 0;
    discretise(p, p->J, h, m->d);
    discretise(p, (1.0 - p->load_share) * p->J, h, m->df);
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
static int from_rest(const hil_params_t *p, double J, double *i, double *w, double *dtheta, double v, double hs)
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
    discretise(p, J, hm, d);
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

/*
 * One (sub-)step of hs [s] with inertia J [kg m^2] from (i, w, stuck), the voltage v held: the
 * Coulomb stick test, the moving step, a stop inside the step (then stick or break away for the
 * rest of it). d: discretise(p, J, hs) (NULL: computed here). Returns the angle turned [rad].
 */
static double advance(const hil_params_t *p, double J, const double *d, double hs, double v,
                      double *i, double *w, int *stuck)
{
    double dl[9], dth;
    if (hs <= 0.0)
        return 0.0;
    if (*stuck) {
        *stuck = from_rest(p, J, i, w, &dth, v, hs);
        return dth;
    }
    if (!d) {
        discretise(p, J, hs, dl);
        d = dl;
    }
    {
        double sgn = *w > 0.0 ? 1.0 : -1.0;
        double T = -sgn * p->Tc;   /* Coulomb torque opposes the motion [N m], Eq. (2) */
        double i_new = d[0] * *i + d[1] * *w + d[4] * v + d[6] * T;
        double w_new = d[2] * *i + d[3] * *w + d[5] * v + d[7] * T;
        if (w_new * sgn <= 0.0) {
            /* omega reaches zero inside the step, at about tau: stop there, then
             * stick or break away (maybe the other way) for the rest of the step */
            double tau = hs * *w / (*w - w_new), dc[9], d2;
            discretise(p, J, tau, dc);
            dth = 0.5 * *w * tau;
            *i = dc[0] * *i + dc[1] * *w + dc[4] * v + dc[6] * T;
            *stuck = from_rest(p, J, i, w, &d2, v, hs - tau);
            return dth + d2;
        }
        dth = 0.5 * (*w + w_new) * hs;   /* trapezoidal angle */
        *i = i_new;
        *w = w_new;
        return dth;
    }
}

/* Backlash (motor.h): the motor side and the load, together or apart, over one step h. */
static void backlash_step(hil_motor_t *m, double v)
{
    const hil_params_t *p = &m->p;
    double h = m->h, hg = 0.5 * p->gap;
    double J = p->J, Jf = (1.0 - p->load_share) * p->J, Jl = J - Jf;
    if (m->contact != 0) {
        double i1 = m->i, w1 = m->w;
        int st1 = m->stuck;
        double dth = advance(p, J, m->d, h, v, &i1, &w1, &st1);
        if ((double)m->contact * (w1 - m->w) >= 0.0) {
            /* the motor side pushes the load (or both rest): they turn together */
            m->i = i1;
            m->w = w1;
            m->stuck = st1;
            m->theta += dth;
            m->wl = m->w;
            return;
        }
        m->contact = 0;     /* the motor side falls back from the load: it moves alone */
    }
    {
        double i1 = m->i, w1 = m->w, dnew;
        int st1 = m->stuck;
        double dth = advance(p, Jf, m->df, h, v, &i1, &w1, &st1);
        dnew = m->delta + dth - m->wl * h;
        if (-hg <= dnew && dnew <= hg) {
            m->i = i1;
            m->w = w1;
            m->stuck = st1;
            m->theta += dth;
            m->delta = dnew;
        } else {
            /* the gap closes at the fraction f of the step (delta interpolated linearly) */
            double s = dnew > hg ? 1.0 : -1.0;
            double f = (s * hg - m->delta) / (dnew - m->delta);
            m->theta += advance(p, Jf, NULL, f * h, v, &m->i, &m->w, &m->stuck);
            /* inelastic impact: angular momentum kept, then the two turn together */
            m->w = (Jf * m->w + Jl * m->wl) / J;
            m->stuck = m->w == 0.0;
            m->delta = s * hg;
            m->contact = (int)s;
            m->theta += advance(p, J, NULL, (1.0 - f) * h, v, &m->i, &m->w, &m->stuck);
            m->wl = m->w;
        }
    }
}

void hil_motor_step(hil_motor_t *m, double v)
{
    const hil_params_t *p = &m->p;
    if (v > p->v_supply)
        v = p->v_supply;
    else if (v < -p->v_supply)
        v = -p->v_supply;
    if (p->gap > 0.0)
        backlash_step(m, v);
    else
        m->theta += advance(p, p->J, m->d, m->h, v, &m->i, &m->w, &m->stuck);
}

double hil_motor_theta_load(const hil_motor_t *m)
{
    return m->theta - m->delta;
}

long hil_motor_counts(const hil_motor_t *m)
{
    /* as labkit.sim.counts_from_angle */
    double th = m->p.encoder_load ? hil_motor_theta_load(m) : m->theta;
    return (long)floor(th * (double)m->p.cpr / (2.0 * M_PI) + 1e-9);
}
