/*
 * motor.h - the EMG30 model of the simulated Arduino: the paper's Eqs. (1)-(5)
 * at the output shaft, the same physics as labkit (labkit/kernel.py):
 *
 *   U_a = e + R_a i_a + L_a di_a/dt        (1)
 *   T_L = T_d - T_c - B omega              (2)
 *   T_d = K_s i_a                          (3)
 *   e   = K_s omega                        (4)
 *   T_L = J domega/dt                      (5)
 *
 * State x = [i_a, omega]: dx/dt = A x + b_v U + b_t T with
 * A = [[-R/L, -Ks/L], [Ks/J, -B/J]], b_v = [1/L, 0], b_t = [0, 1/J], where T is
 * the Coulomb torque. Over one step h the voltage is held, so the step is exact
 * (zero-order hold): x+ = Phi x + g_v U + g_t T, Phi = e^(A h),
 * [g_v g_t] = A^-1 (Phi - I) [b_v b_t].
 *
 * Coulomb friction sticks: at rest the shaft stays at omega = 0 while
 * |K_s i_a| <= T_c (only the current evolves, as an R-L circuit); the instant
 * the drive torque reaches T_c inside a step is solved for, and so is the
 * instant a step carries omega through zero, where the shaft stops and sticks
 * or breaks away for the rest of the step (as labkit.kernel does).
 *
 * Parameters are passed by labkit (labkit.params.MotorParams), never defaulted
 * here, so that labkit stays the one source of truth.
 */
#ifndef HIL_MOTOR_H
#define HIL_MOTOR_H

typedef struct {
    double Ra;        /* armature resistance  [ohm] */
    double La;        /* armature inductance  [H] */
    double Ks;        /* torque = back-EMF constant, output shaft  [N m/A = V s/rad] */
    double J;         /* total inertia at the output shaft  [kg m^2] */
    double B;         /* viscous friction  [N m s/rad] */
    double Tc;        /* Coulomb friction torque  [N m] */
    double v_supply;  /* driver supply  [V] */
    int cpr;          /* encoder counts per output revolution (4x decoding) */
} hil_params_t;

typedef struct {
    hil_params_t p;
    double h;          /* integration step  [s] */
    double d[9];       /* step matrices: e^(A h) (4, row major), g_v (2) [A/V, (rad/s)/V],
                          g_t (2) [A/(N m), (rad/s)/(N m)], e^(-R h / L) */
    double i;          /* armature current  [A] */
    double w;          /* output-shaft speed  [rad/s] */
    double theta;      /* output-shaft angle  [rad] */
    int stuck;         /* 1 while Coulomb friction holds the shaft */
} hil_motor_t;

/** Returns 0, or -1 with a message in err[] if a parameter is impossible. */
int hil_motor_init(hil_motor_t *m, const hil_params_t *p, double h, char *err, int errlen);

/** Advance one step h with the applied voltage v  [V] (clamped to the supply). */
void hil_motor_step(hil_motor_t *m, double v);

/** The encoder count for the present angle: floor(theta cpr / 2 pi). */
long hil_motor_counts(const hil_motor_t *m);

#endif
