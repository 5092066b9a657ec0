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
 * Backlash (gap > 0; labkit.motor.effects.gearbox.Backlash, labkit/motor/kernel.py): the
 * inertia is split at the gearbox, the motor side J_m = (1 - s) J (rotor and gears, with all
 * the friction) and the load J_l = s J beyond a dead angle g, delta = theta - theta_load in
 * [-g/2, g/2]. Inside the gap the motor side moves by Eqs. (1)-(5) with J_m and the load
 * coasts; when delta reaches +/- g/2 inside a step (delta interpolated linearly) the two meet
 * in an inelastic impact that keeps angular momentum, w = (J_m w + J_l w_l) / J, and turn
 * together with J while the motor side pushes (at +g/2 while it accelerates forwards, at -g/2
 * backwards); otherwise it leaves the load. A run starts with the load in the middle of the
 * gap. The encoder reads the motor side (the EMG30's) or, with encoder_load, the load.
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
    double gap;       /* backlash: dead angle at the output shaft  [rad] (0: none) */
    double load_share;/* backlash: share of J beyond the gap  [1] */
    int encoder_load; /* 1: the encoder reads the load's angle (beyond the gap), 0: the motor side */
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
    double df[9];      /* backlash: the step matrices of the motor side alone (J_m) */
    double wl;         /* backlash: the load's speed  [rad/s] */
    double delta;      /* backlash: theta - theta_load  [rad], in [-gap/2, gap/2] */
    int contact;       /* backlash: +1 pushing forwards at +gap/2, -1 backwards, 0 apart */
} hil_motor_t;

/** Returns 0, or -1 with a message in err[] if a parameter is impossible. */
int hil_motor_init(hil_motor_t *m, const hil_params_t *p, double h, char *err, int errlen);

/** Advance one step h with the applied voltage v  [V] (clamped to the supply). */
void hil_motor_step(hil_motor_t *m, double v);

/** The encoder count for the present angle: floor(theta cpr / 2 pi) (of the load with encoder_load). */
long hil_motor_counts(const hil_motor_t *m);

/** The load's angle  [rad] (theta without backlash). */
double hil_motor_theta_load(const hil_motor_t *m);

#endif
