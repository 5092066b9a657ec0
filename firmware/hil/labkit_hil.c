/*
 * labkit_hil.c - a simulated Arduino Uno for the EMG30 lab.
 *
 * Runs the compiled firmware (labkit_motor.elf) on simavr's ATmega328P at
 * 16 MHz and closes the loop through a simulated motor and driver:
 *
 *   firmware --(OCR1A/ICR1 duty, DIR pin 7, nD2 pin 4)--> driver model: U = +/- duty * Vsup
 *   driver   --U--> motor model (motor.c: paper Eqs. 1-5, exact ZOH, sticking Coulomb friction)
 *   motor    --theta--> quadrature encoder on pins 2/3 (INT0/INT1), 4x, cpr counts/rev
 *            (the motor side, or with --encoder load the load beyond a --backlash dead angle)
 *   motor    --|i|--> MC33926 current feedback on A0 (525 mV/A)
 *   harness  --nSF (pin 12)--> driver fault injection (--fault-at, SIGUSR1)
 *
 * UART0 is bridged to a pseudo-terminal (uart_bridge.c); its path is printed
 * on stdout as "PTY /dev/pts/N" (--link makes a symlink to it as well). No
 * byte is lost either way: when the host reads slower than the firmware
 * writes, the simulation stops and waits for it (back-pressure, see
 * serve_uart()); the host's input is fed in only while the UART has room.
 * Output while no program has the port open is discarded, as on a real board.
 *
 * The motor parameters are required options: labkit passes its own values
 * (`labkit hil`, labkit.hil.SimulatedArduino), so labkit.params stays the one
 * source of truth.
 *
 * Signals: SIGINT/SIGTERM/SIGHUP stop; SIGUSR1 pulls nSF low for --fault-for
 * seconds (a driver fault); SIGUSR2 resets the board (as the reset button or a
 * DTR pulse on a real Uno).
 *
 * Stdout carries only the start-up lines (PTY, LINK, TRUTH, READY); warnings
 * and the final statistics go to stderr.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include <avr_adc.h>
#include <avr_extint.h>
#include <avr_ioport.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_irq.h>
#include <sim_core.h>
#include <sim_cycle_timers.h>
#include <sim_interrupts.h>

#include "motor.h"
#include "uart_bridge.h"

#define F_CPU_HZ 16000000u   /* Arduino Uno crystal */

/* The UART bridge (uart_bridge.h). It passes each line on as soon as the
 * firmware has written it, and looks for host input every UART_POLL_S of
 * simulated time (at 115200 baud, PROTOCOL.md, about 6 characters; the UART's
 * receive FIFO holds 64): at most 0.5 ms of simulated latency for a command. */
#define UART_POLL_S 0.5e-3        /* [s] sim time between looks at the pty */
#define UART_BACKLOG_HIGH 4096u   /* [bytes] output the host has not taken: stop the simulation ... */
#define UART_BACKLOG_LOW 1024u    /* [bytes] ... until it is down to this */
/* --fast: the output the host has not read yet, in the pty (tens of kB fit there: some
 * seconds of simulated time at 10-20x real time, enough for a host that is only waiting for
 * a core to let the board's watchdog latch a fault). Above UNREAD_HIGH the simulation waits
 * until the host has read it down to UNREAD_LOW: the board then runs as fast as its host
 * reads, never seconds ahead of it. Looked at every UNREAD_EVERY bytes of output. */
#define UNREAD_HIGH 1024u         /* [bytes] about 25 sample lines */
#define UNREAD_LOW 256u           /* [bytes] */
#define UNREAD_EVERY 256u         /* [bytes] */

/* ATmega328P data-space addresses (datasheet, "Register Summary") */
#define R_PINB 0x23
#define R_DDRB 0x24
#define R_PORTB 0x25
#define R_PIND 0x29
#define R_DDRD 0x2A
#define R_PORTD 0x2B
#define R_TCCR1A 0x80
#define R_TCCR1B 0x81
#define R_ICR1L 0x86
#define R_ICR1H 0x87
#define R_OCR1AL 0x88
#define R_OCR1AH 0x89

/* Uno pins (REFERENCE.md: Pololu Dual MC33926 shield default map) */
#define BIT_ENC_A 2     /* pin 2 = PD2 (INT0) */
#define BIT_ENC_B 3     /* pin 3 = PD3 (INT1) */
#define BIT_ENABLE 4    /* pin 4 = PD4: MC33926 nD2 / L6207 ENA */
#define BIT_DIR 7       /* pin 7 = PD7: MC33926 M1DIR / L6207 IN2 */
#define BIT_PWM 1       /* pin 9 = PB1 = OC1A: M1PWM / IN1 */
#define BIT_NSF 4       /* pin 12 = PB4: MC33926 nSF */

enum { DRV_MC33926, DRV_L6207 };

/* ---- options ------------------------------------------------------------- */
static struct {
    const char *firmware;
    hil_params_t p;
    unsigned have;            /* bit per required motor option */
    int driver;
    double isense_mv_per_a;   /* current feedback gain  [mV/A] */
    int realtime;
    const char *link;
    const char *truth;
    double truth_period;      /* [s] */
    double step;              /* physics step  [s] */
    double fault_at;          /* [s] sim time, < 0: never */
    double fault_for;         /* [s] */
    double duration;          /* [s] sim time, <= 0: until stopped */
    long parent;              /* exit when this process is gone (0: off) */
    int library_run;          /* use simavr's own run loop (for benchmarks) */
} opt = {
    .firmware = NULL, .driver = DRV_MC33926, .isense_mv_per_a = -1, .realtime = 1,
    .truth_period = 1e-3, .step = 50e-6, .fault_at = -1, .fault_for = 0.05,
    .duration = 0, .parent = 0,
};

/* ---- simulation state ------------------------------------------------------ */
static avr_t *avr;
static uart_bridge_t uart;
static hil_motor_t motor;
static avr_irq_t *irq_enc_a, *irq_enc_b, *irq_enable, *irq_nsf, *irq_adc0;
static avr_cycle_count_t step_cycles;
static long enc_count;          /* count the encoder pins show */
static unsigned enc_state;      /* A | B << 1 on the pins */
static unsigned long enc_multi; /* steps that moved more than one count (too coarse) */
static uint32_t adc_mV = 0xffffffffu;
static int nsf_level = 1;       /* 1 = ok, 0 = fault asserted */
static double fault_until = -1; /* sim time [s] the injected fault ends */
static FILE *truth;
static double next_truth;       /* [s] */
static double v_applied;        /* [V], last step */
static struct timespec wall0;   /* real-time anchor: wall time of sim t = 0 (moved by re-anchors and waits) */
static struct timespec wall_start;
static double next_pace;        /* [s] sim */
static double max_lag;          /* [s] wall behind sim, realtime mode */
static unsigned long re_anchors;
static unsigned long resets;
static unsigned long host_waits;  /* times the simulation stopped for a slow host */
static unsigned long long unread_checked;  /* uart.bytes_out when the host's unread output was last looked at */
static double host_wait_s;        /* [s] wall time spent so */
static int warned_mode;

static volatile sig_atomic_t sig_stop, sig_fault, sig_reset;

static void on_signal(int sig)
{
    if (sig == SIGUSR1)
        sig_fault = 1;
    else if (sig == SIGUSR2)
        sig_reset = 1;
    else
        sig_stop = 1;
}

static double wall_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)(t.tv_sec - wall0.tv_sec) + 1e-9 * (double)(t.tv_nsec - wall0.tv_nsec);
}

static double sim_time(avr_cycle_count_t cycle)
{
    return (double)cycle / (double)F_CPU_HZ;
}

static void die(const char *fmt, const char *arg)
{
    fprintf(stderr, "labkit-hil: error: ");
    fprintf(stderr, fmt, arg);
    fputc('\n', stderr);
    exit(2);
}

/* ---- inputs to the AVR ----------------------------------------------------- */

/* Keep an input pin at `level`, also across the firmware's own PORT writes
 * (simavr re-drives input pins with their "external" value on every write). */
static void set_pin(avr_irq_t *irq, char port, int bit, int level)
{
    static uint8_t ext_mask[2], ext_value[2];
    int k = port == 'D' ? 1 : 0;
    avr_ioport_external_t ext;
    ext_mask[k] |= (uint8_t)(1u << bit);
    if (level)
        ext_value[k] |= (uint8_t)(1u << bit);
    else
        ext_value[k] &= (uint8_t)~(1u << bit);
    ext.name = (unsigned)port;
    ext.mask = ext_mask[k];
    ext.value = ext_value[k];
    avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL(port), &ext);
    avr_raise_irq(irq, (uint32_t)level);
    /* the PIN register itself (a reset clears it while the irq keeps its value) */
    {
        uint16_t r = port == 'D' ? R_PIND : R_PINB;
        if (level)
            avr->data[r] |= (uint8_t)(1u << bit);
        else
            avr->data[r] &= (uint8_t)~(1u << bit);
    }
}

/* Quadrature state for a count: 0 -> 1 -> 3 -> 2 (A leads B going positive). */
static unsigned gray_of(long count)
{
    static const unsigned g[4] = {0, 1, 3, 2};
    return g[((count % 4) + 4) % 4];
}

static void show_encoder(void)
{
    unsigned s = gray_of(enc_count);
    if ((s ^ enc_state) & 1u)
        set_pin(irq_enc_a, 'D', BIT_ENC_A, (int)(s & 1u));
    if ((s ^ enc_state) & 2u)
        set_pin(irq_enc_b, 'D', BIT_ENC_B, (int)((s >> 1) & 1u));
    enc_state = s;
}

/* Move the encoder pins to the motor's angle, one quadrature state at a time. */
static void update_encoder(void)
{
    long target = hil_motor_counts(&motor);
    long moved = labs(target - enc_count);
    if (moved > 1)
        enc_multi++;
    while (enc_count != target) {
        enc_count += target > enc_count ? 1 : -1;
        show_encoder();
    }
}

/* Current feedback: V_FB = gain * |i| (MC33926: 525 mV/A), 0..5 V at the ADC. */
static void update_current_sense(void)
{
    double mv = opt.isense_mv_per_a * fabs(motor.i);
    uint32_t v = mv >= 5000.0 ? 5000u : (uint32_t)(mv + 0.5);
    if (v != adc_mV) {
        avr_raise_irq(irq_adc0, v);
        adc_mV = v;
    }
}

static void set_nsf(int level)
{
    if (level == nsf_level)
        return;
    nsf_level = level;
    if (opt.driver == DRV_MC33926)
        set_pin(irq_nsf, 'B', BIT_NSF, level);
    else
        set_pin(irq_enable, 'D', BIT_ENABLE, level);   /* L6207 pulls ENA low */
}

/* ---- outputs of the AVR: the driver ------------------------------------- */

/* Average bridge voltage [V] for the present pin and timer state. */
static double driver_voltage(void)
{
    const uint8_t *d = avr->data;
    uint8_t tccr1a = d[R_TCCR1A], tccr1b = d[R_TCCR1B];
    unsigned com1a = (tccr1a >> 6) & 3u;
    unsigned wgm = (tccr1a & 3u) | ((tccr1b >> 1) & 0x0cu);
    unsigned top = (unsigned)d[R_ICR1L] | ((unsigned)d[R_ICR1H] << 8);
    unsigned ocr = (unsigned)d[R_OCR1AL] | ((unsigned)d[R_OCR1AH] << 8);
    int pwm_out = (d[R_DDRB] >> BIT_PWM) & 1;
    int dir = (d[R_PORTD] >> BIT_DIR) & 1 && (d[R_DDRD] >> BIT_DIR) & 1;
    double duty;      /* fraction of the period pin 9 is high */

    if (!pwm_out) {
        duty = 0.0;   /* pin 9 is an input: the driver input is pulled low */
    } else if (com1a == 0) {
        duty = (d[R_PORTB] >> BIT_PWM) & 1 ? 1.0 : 0.0;
    } else {
        if (wgm != 8 && wgm != 10 && wgm != 14 && !warned_mode) {
            fprintf(stderr, "labkit-hil: warning: timer1 in mode %u, expected 8 "
                            "(PWM, TOP = ICR1); the duty cycle may be wrong\n", wgm);
            warned_mode = 1;
        }
        duty = top ? (ocr >= top ? 1.0 : (double)ocr / (double)top) : 0.0;
        if (com1a == 3)
            duty = 1.0 - duty;   /* inverting */
        if ((tccr1b & 7u) == 0)
            duty = 0.0;          /* timer stopped */
    }

    if (opt.driver == DRV_MC33926) {
        /* nD2 low disables the outputs (modelled as 0 V) */
        int enabled = (d[R_PORTD] >> BIT_ENABLE) & 1 && (d[R_DDRD] >> BIT_ENABLE) & 1;
        if (!enabled || !nsf_level)
            return 0.0;
        return (dir ? -duty : duty) * motor.p.v_supply;
    }
    /* L6207: OUT1 - OUT2 = (IN1 - IN2) Vsup on average; ENA low (driven by the
     * firmware, or by an injected fault) disables the bridge */
    {
        int ena_driven_low = ((d[R_DDRD] >> BIT_ENABLE) & 1) && !((d[R_PORTD] >> BIT_ENABLE) & 1);
        if (ena_driven_low || !nsf_level)
            return 0.0;
        return (duty - (dir ? 1.0 : 0.0)) * motor.p.v_supply;
    }
}

/* ---- the physics step (a simavr cycle timer, every opt.step of sim time) - */
static avr_cycle_count_t physics_step(struct avr_t *a, avr_cycle_count_t when, void *param)
{
    double t = sim_time(when);
    (void)a;
    (void)param;

    /* driver fault window (nSF low) */
    if (sig_fault) {
        sig_fault = 0;
        fault_until = t + opt.fault_for;
    }
    if (opt.fault_at >= 0 && t >= opt.fault_at) {
        fault_until = opt.fault_at + opt.fault_for;
        opt.fault_at = -1;
    }
    set_nsf(t < fault_until ? 0 : 1);

    v_applied = driver_voltage();
    hil_motor_step(&motor, v_applied);     /* Eqs. (1)-(5) over one step */
    update_encoder();
    update_current_sense();

    if (truth && t + 1e-12 >= next_truth) {
        fprintf(truth, "%.6f,%.4f,%.6f,%.6f,%.6f,%ld,%d,%.6f\n", t, v_applied, motor.i, motor.w,
                motor.theta, hil_motor_counts(&motor), nsf_level, hil_motor_theta_load(&motor));
        next_truth += opt.truth_period;
    }

    if (t >= next_pace) {
        static unsigned paced;
        next_pace = t + 1e-3;
        if (truth && ++paced % 50u == 0)
            fflush(truth);                 /* every 50 ms: readers can follow the file */
        if (opt.realtime) {
            double ahead = t - wall_now();
            if (ahead > 2e-4) {
                struct timespec ts;
                ts.tv_sec = (time_t)ahead;
                ts.tv_nsec = (long)((ahead - (double)ts.tv_sec) * 1e9);
                nanosleep(&ts, NULL);
            } else if (-ahead > max_lag) {
                max_lag = -ahead;
            }
            if (ahead < -0.2) {
                /* more than 200 ms behind (host overloaded or stopped): do not
                 * race to catch up, restart the pacing from now */
                fprintf(stderr, "labkit-hil: warning: %.0f ms behind real time at t = %.3f s; "
                                "pacing restarted\n", -ahead * 1e3, t);
                clock_gettime(CLOCK_MONOTONIC, &wall0);
                wall0.tv_sec -= (time_t)t;
                wall0.tv_nsec -= (long)((t - floor(t)) * 1e9);
                if (wall0.tv_nsec < 0) {
                    wall0.tv_nsec += 1000000000L;
                    wall0.tv_sec -= 1;
                }
                re_anchors++;
            }
        }
        if (opt.parent && getppid() != (pid_t)opt.parent)
            sig_stop = 1;                  /* labkit went away: do not linger */
        if (opt.duration > 0 && t >= opt.duration)
            sig_stop = 1;
    }
    return when + step_cycles;
}

/* Shift the real-time anchor by `seconds` [s]: the wall clock that passed
 * while the simulation stood still does not count as simulated time. */
static void pause_clock(double seconds)
{
    long ns = (long)(seconds * 1e9);
    wall0.tv_sec += (time_t)(ns / 1000000000L);
    wall0.tv_nsec += ns % 1000000000L;
    if (wall0.tv_nsec >= 1000000000L) {
        wall0.tv_nsec -= 1000000000L;
        wall0.tv_sec += 1;
    }
}

/*
 * Serve the pty (when uart.due: a line to pass on, input the UART can take, or
 * UART_POLL_S): pass the firmware's output on, read the host's input, feed it
 * to the UART while it has room.
 *
 * Back-pressure: when the host has not taken UART_BACKLOG_HIGH bytes, the
 * simulation stops here until it has read them down to UART_BACKLOG_LOW (or
 * closed the port, or a signal stops the harness). The simulated board cannot
 * tell: its clock stands still meanwhile. --fast: the device simply runs at the
 * speed the host reads. --realtime: the wait is taken out of the pacing
 * (pause_clock), so the device clock does not jump ahead or race to catch up
 * afterwards; it is behind the wall clock by the wait, and a wait of more than
 * 0.5 s is reported on stderr. (A real Uno would instead lose the bytes its
 * USB-serial chip cannot pass on; here nothing is lost.)
 *
 * --fast also stops for the output the pty holds unread (UNREAD_HIGH): the
 * pty takes tens of kB before the bridge's own backlog grows, so a host that
 * waits for a core would otherwise fall seconds of simulated time behind.
 */
static double seconds_since(const struct timespec *t0)
{
    struct timespec t1;
    clock_gettime(CLOCK_MONOTONIC, &t1);
    return (double)(t1.tv_sec - t0->tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0->tv_nsec);
}

/* --fast: wait while the host has more than UNREAD_LOW bytes of output unread (see UNREAD_HIGH). */
static void wait_for_host_to_read(void)
{
    struct timespec t0, nap = {0, 1000000L};   /* 1 ms between looks */
    clock_gettime(CLOCK_MONOTONIC, &t0);
    while (uart_bridge_unread(&uart) > UNREAD_LOW && !sig_stop) {
        nanosleep(&nap, NULL);
        uart_bridge_service(&uart);           /* the host's commands meanwhile; a closed port ends it */
        if (opt.parent && getppid() != (pid_t)opt.parent)
            sig_stop = 1;
    }
    host_waits++;
    host_wait_s += seconds_since(&t0);
}

static void serve_uart(void)
{
    struct timespec t0;
    double waited;

    uart_bridge_service(&uart);
    if (!opt.realtime && uart.bytes_out - unread_checked >= UNREAD_EVERY) {
        unread_checked = uart.bytes_out;
        if (uart_bridge_unread(&uart) > UNREAD_HIGH)
            wait_for_host_to_read();
    }
    if (uart_bridge_pending(&uart) <= UART_BACKLOG_HIGH)
        return;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    while (uart_bridge_pending(&uart) > UART_BACKLOG_LOW && !sig_stop) {
        uart_bridge_wait(&uart, 100);     /* [ms] then look at the signals and the parent again */
        uart_bridge_service(&uart);       /* discards the backlog if the host closed the port */
        if (opt.parent && getppid() != (pid_t)opt.parent)
            sig_stop = 1;
    }
    waited = seconds_since(&t0);
    host_waits++;
    host_wait_s += waited;
    if (opt.realtime) {
        pause_clock(waited);
        if (waited > 0.5)
            fprintf(stderr, "labkit-hil: warning: the host did not read the serial port for %.1f s; "
                            "the simulated board waited for it at t = %.3f s (nothing lost)\n",
                    waited, sim_time(avr->cycle));
    }
}

/*
 * One step of the AVR: run an instruction, fire the due cycle timers (our
 * physics step among them), serve interrupts. The library's own step does the
 * same but, while the firmware idles in SLEEP, waits on the wall clock (usleep)
 * to match simulated time; here pacing is physics_step's job (--realtime), so
 * a sleeping AVR just skips ahead to its next timer event.
 */
static void hil_run(avr_t *a)
{
    avr_flashaddr_t next_pc = a->pc;
    avr_cycle_count_t idle;
    if (a->state == cpu_Running)
        next_pc = avr_run_one(a);
    idle = avr_cycle_timer_process(a);   /* cycles until the next timer event */
    a->pc = next_pc;
    if (a->state == cpu_Sleeping) {
        if (!a->sreg[S_I]) {             /* asleep with interrupts off: never wakes */
            a->state = cpu_Done;
            return;
        }
        a->cycle += 1 + idle;
    }
    if ((a->state == cpu_Running || a->state == cpu_Sleeping) && a->interrupt_state)
        avr_service_interrupts(a);
}

/* After a reset simavr has cleared its timers and the I/O registers. */
static void after_reset(void);
static void (*core_reset)(struct avr_t *a);

/* Called by avr_reset() (our SIGUSR2, or the AVR watchdog) after it has cleared
 * the cycle timers and the I/O registers. */
static void on_reset(struct avr_t *a)
{
    if (core_reset)
        core_reset(a);
    resets++;
    uart_bridge_avr_reset(&uart);
    after_reset();
}

static void after_reset(void)
{
    avr_cycle_timer_register(avr, step_cycles, physics_step, NULL);
    /* The firmware uses INT0/INT1 on any change. Before it sets EICRA they are
     * in low-level mode, in which simavr polls a low pin on every cycle until
     * it goes high: that would slow the simulation down tenfold. */
    avr_extint_set_strict_lvl_trig(avr, 0, 0);
    avr_extint_set_strict_lvl_trig(avr, 1, 0);
    /* re-assert the inputs */
    set_pin(irq_enc_a, 'D', BIT_ENC_A, (int)(enc_state & 1u));
    set_pin(irq_enc_b, 'D', BIT_ENC_B, (int)((enc_state >> 1) & 1u));
    if (opt.driver == DRV_MC33926)
        set_pin(irq_nsf, 'B', BIT_NSF, nsf_level);
    else
        set_pin(irq_enable, 'D', BIT_ENABLE, nsf_level);
    avr_raise_irq(irq_adc0, adc_mV == 0xffffffffu ? 0 : adc_mV);
}

/* ---- command line ------------------------------------------------------------ */
static void usage(FILE *f)
{
    fprintf(f,
        "usage: labkit-hil --firmware ELF --Ra OHM --La H --Ks VS_PER_RAD --J KG_M2\n"
        "                  --B NMS_PER_RAD --Tc NM --vsup V [--cpr N] [options]\n"
        "Runs the labkit firmware on a simulated ATmega328P wired to a simulated EMG30.\n"
        "Normally started by `labkit hil` or labkit.hil.SimulatedArduino, which pass\n"
        "labkit's motor parameters (labkit.params).\n\n"
        "motor (output shaft, paper Eqs. 1-5):\n"
        "  --Ra OHM   armature resistance        --La H     armature inductance\n"
        "  --Ks V*s/rad  torque/back-EMF constant --J KG*M^2 total inertia\n"
        "  --B N*m*s/rad viscous friction         --Tc N*m   Coulomb friction\n"
        "  --vsup V   driver supply              --cpr N    encoder counts/rev (360)\n"
        "options:\n"
        "  --realtime        pace the simulation against the wall clock (default)\n"
        "  --fast            run as fast as the host allows\n"
        "  --link PATH       make PATH a symlink to the pty\n"
        "  --truth-log FILE  CSV of the true motor: t [s], v [V], i [A], omega [rad/s],\n"
        "                    theta [rad], counts, nsf (1 ok, 0 fault)\n"
        "  --truth-period S  truth-log interval (default 0.001 s)\n"
        "  --backlash RAD    gearbox dead angle at the output shaft (labkit's backlash effect)\n"
        "  --load-share S    share of J beyond the dead angle (0..0.99)\n"
        "  --encoder motor|load  where the encoder is (default motor, the EMG30's)\n"
        "  --step S          physics step (default 50e-6 s)\n"
        "  --driver mc33926|l6207   which bridge the firmware was built for\n"
        "  --isense MV_PER_A current feedback gain on A0 (default 525, MC33926)\n"
        "  --fault-at S      pull nSF low at sim time S ...\n"
        "  --fault-for S     ... for S seconds (default 0.05; also for SIGUSR1)\n"
        "  --duration S      stop after S seconds of simulated time\n"
        "  --parent PID      exit when process PID is gone\n"
        "  --simavr-run      use simavr's own run loop, which also waits on the wall\n"
        "                    clock while the firmware idles (for comparison only)\n");
}

static double number(const char *name, const char *s)
{
    char *end;
    double v;
    errno = 0;
    v = strtod(s, &end);
    if (errno || end == s || *end != '\0' || !isfinite(v)) {
        fprintf(stderr, "labkit-hil: error: --%s needs a number, got '%s'\n", name, s);
        exit(2);
    }
    return v;
}

static void parse_args(int argc, char **argv)
{
    enum { O_RA = 1, O_LA, O_KS, O_J, O_B, O_TC, O_VSUP, O_CPR, O_FW, O_RT, O_FAST, O_LINK,
           O_TRUTH, O_TPER, O_STEP, O_DRV, O_ISENSE, O_FAT, O_FFOR, O_DUR, O_PARENT, O_LIBRUN,
           O_HELP, O_GAP, O_SHARE, O_ENC };
    static const struct option lo[] = {
        {"Ra", 1, 0, O_RA}, {"La", 1, 0, O_LA}, {"Ks", 1, 0, O_KS}, {"J", 1, 0, O_J},
        {"B", 1, 0, O_B}, {"Tc", 1, 0, O_TC}, {"vsup", 1, 0, O_VSUP}, {"cpr", 1, 0, O_CPR},
        {"firmware", 1, 0, O_FW}, {"realtime", 0, 0, O_RT}, {"fast", 0, 0, O_FAST},
        {"link", 1, 0, O_LINK}, {"truth-log", 1, 0, O_TRUTH}, {"truth-period", 1, 0, O_TPER},
        {"step", 1, 0, O_STEP}, {"driver", 1, 0, O_DRV}, {"isense", 1, 0, O_ISENSE},
        {"fault-at", 1, 0, O_FAT}, {"fault-for", 1, 0, O_FFOR}, {"duration", 1, 0, O_DUR},
        {"parent", 1, 0, O_PARENT}, {"simavr-run", 0, 0, O_LIBRUN}, {"help", 0, 0, O_HELP},
        {"backlash", 1, 0, O_GAP}, {"load-share", 1, 0, O_SHARE}, {"encoder", 1, 0, O_ENC},
        {0, 0, 0, 0},
    };
    static const char *required[] = {"Ra", "La", "Ks", "J", "B", "Tc", "vsup"};
    int c, rt = 0, fast = 0;
    opt.p.cpr = 360;   /* EMG30 datasheet; labkit passes counts_per_rev anyway */
    opt.p.gap = 0.0;   /* no backlash unless labkit passes its effect */
    opt.p.load_share = 0.0;
    opt.p.encoder_load = 0;
    while ((c = getopt_long(argc, argv, "h", lo, NULL)) != -1) {
        switch (c) {
        case O_RA: opt.p.Ra = number("Ra", optarg); opt.have |= 1u; break;
        case O_LA: opt.p.La = number("La", optarg); opt.have |= 2u; break;
        case O_KS: opt.p.Ks = number("Ks", optarg); opt.have |= 4u; break;
        case O_J: opt.p.J = number("J", optarg); opt.have |= 8u; break;
        case O_B: opt.p.B = number("B", optarg); opt.have |= 16u; break;
        case O_TC: opt.p.Tc = number("Tc", optarg); opt.have |= 32u; break;
        case O_VSUP: opt.p.v_supply = number("vsup", optarg); opt.have |= 64u; break;
        case O_CPR: opt.p.cpr = (int)number("cpr", optarg); break;
        case O_FW: opt.firmware = optarg; break;
        case O_RT: rt = 1; opt.realtime = 1; break;
        case O_FAST: fast = 1; opt.realtime = 0; break;
        case O_LINK: opt.link = optarg; break;
        case O_TRUTH: opt.truth = optarg; break;
        case O_TPER: opt.truth_period = number("truth-period", optarg); break;
        case O_STEP: opt.step = number("step", optarg); break;
        case O_DRV:
            if (!strcmp(optarg, "mc33926")) opt.driver = DRV_MC33926;
            else if (!strcmp(optarg, "l6207")) opt.driver = DRV_L6207;
            else die("--driver must be mc33926 or l6207, got '%s'", optarg);
            break;
        case O_ISENSE: opt.isense_mv_per_a = number("isense", optarg); break;
        case O_FAT: opt.fault_at = number("fault-at", optarg); break;
        case O_FFOR: opt.fault_for = number("fault-for", optarg); break;
        case O_DUR: opt.duration = number("duration", optarg); break;
        case O_PARENT: opt.parent = (long)number("parent", optarg); break;
        case O_LIBRUN: opt.library_run = 1; break;
        case O_GAP: opt.p.gap = number("backlash", optarg); break;
        case O_SHARE: opt.p.load_share = number("load-share", optarg); break;
        case O_ENC:
            if (!strcmp(optarg, "motor")) opt.p.encoder_load = 0;
            else if (!strcmp(optarg, "load")) opt.p.encoder_load = 1;
            else die("--encoder must be motor or load, got '%s'", optarg);
            break;
        case O_HELP: case 'h': usage(stdout); exit(0);
        default: usage(stderr); exit(2);
        }
    }
    if (optind < argc)
        die("unexpected argument '%s' (the firmware is given with --firmware)", argv[optind]);
    if (rt && fast)
        die("%s", "--realtime and --fast exclude each other");
    for (unsigned k = 0; k < 7; k++)
        if (!(opt.have & (1u << k))) {
            fprintf(stderr, "labkit-hil: error: missing --%s. The motor parameters come from "
                            "labkit: run `labkit hil` (or labkit.hil.SimulatedArduino), which "
                            "passes labkit.params values.\n", required[k]);
            exit(2);
        }
    if (!opt.firmware)
        die("%s", "missing --firmware ELF (firmware/build/labkit_motor.elf; run `make firmware`)");
    if (opt.isense_mv_per_a < 0)
        opt.isense_mv_per_a = opt.driver == DRV_MC33926 ? 525.0 : 0.0;
    if (!(opt.truth_period > 0))
        die("%s", "--truth-period must be > 0 s");
    if (!(opt.fault_for > 0))
        die("%s", "--fault-for must be > 0 s");
}

int main(int argc, char **argv)
{
    elf_firmware_t fw;
    char err[200];
    struct sigaction sa;
    double wall_end;

    parse_args(argc, argv);
    if (hil_motor_init(&motor, &opt.p, opt.step, err, (int)sizeof err) != 0)
        die("%s", err);

    memset(&fw, 0, sizeof fw);
    if (access(opt.firmware, R_OK) != 0 || elf_read_firmware(opt.firmware, &fw) != 0)
        die("cannot read the firmware '%s'; run `make firmware` first", opt.firmware);
    strcpy(fw.mmcu, "atmega328p");
    fw.frequency = F_CPU_HZ;
    fw.vcc = fw.avcc = fw.aref = 5000;   /* [mV] Uno: 5 V supply and ADC reference */

    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr)
        die("%s", "simavr has no atmega328p core");
    avr_init(avr);
    avr->log = LOG_ERROR;
    if (!opt.library_run)
        avr->run = hil_run;
    avr_load_firmware(avr, &fw);

    if (opt.truth) {
        truth = fopen(opt.truth, "w");
        if (!truth)
            die("cannot write the truth log '%s'", opt.truth);
        fprintf(truth, "# labkit-hil truth log: t [s], v applied [V], i [A], omega [rad/s], "
                       "theta [rad] (motor side), counts (%d/rev), nsf (1 ok, 0 fault), theta_load [rad] "
                       "(beyond the backlash)\n", opt.p.cpr);
        fprintf(truth, "t,v,i,omega,theta,counts,nsf,theta_load\n");
        fflush(truth);
    }

    /* UART0 <-> pty */
    if (uart_bridge_open(&uart, avr, '0', UART_POLL_S, err, (int)sizeof err) != 0)
        die("%s", err);

    irq_enc_a = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), BIT_ENC_A);
    irq_enc_b = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), BIT_ENC_B);
    irq_enable = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), BIT_ENABLE);
    irq_nsf = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), BIT_NSF);
    irq_adc0 = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0);
    if (!irq_enc_a || !irq_enc_b || !irq_enable || !irq_nsf || !irq_adc0)
        die("%s", "simavr did not provide the port/ADC irqs");

    step_cycles = (avr_cycle_count_t)llround(opt.step * F_CPU_HZ);
    if (step_cycles < 1)
        step_cycles = 1;
    motor.h = (double)step_cycles / F_CPU_HZ;   /* exactly the step the timer makes */
    hil_motor_init(&motor, &opt.p, motor.h, err, (int)sizeof err);
    enc_count = 0;
    enc_state = gray_of(0);
    nsf_level = 1;
    after_reset();
    core_reset = avr->reset;
    avr->reset = on_reset;

    if (opt.link) {
        struct stat st;
        if (lstat(opt.link, &st) == 0) {
            if (!S_ISLNK(st.st_mode))
                die("--link %s exists and is not a symlink; not replacing it", opt.link);
            unlink(opt.link);
        }
        if (symlink(uart.slave, opt.link) != 0)
            die("cannot create the symlink '%s'", opt.link);
    }

    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGHUP, &sa, NULL);
    sigaction(SIGUSR1, &sa, NULL);
    sigaction(SIGUSR2, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    printf("PTY %s\n", uart.slave);
    if (opt.link)
        printf("LINK %s\n", opt.link);
    if (opt.truth)
        printf("TRUTH %s\n", opt.truth);
    printf("READY %s %s\n", opt.realtime ? "realtime" : "fast", opt.firmware);
    fflush(stdout);

    clock_gettime(CLOCK_MONOTONIC, &wall0);
    wall_start = wall0;
    while (!sig_stop) {
        int state = avr_run(avr);
        if (avr->cycle >= uart.due)
            serve_uart();                  /* sets the next uart.due */
        if (state == cpu_Done || state == cpu_Crashed) {
            fprintf(stderr, "labkit-hil: error: the simulated AVR stopped (%s) at t = %.3f s\n",
                    state == cpu_Done ? "done" : "crashed", sim_time(avr->cycle));
            break;
        }
        if (sig_reset) {
            sig_reset = 0;
            avr_reset(avr);                /* calls on_reset() */
        }
    }

    {
        struct timespec now;
        clock_gettime(CLOCK_MONOTONIC, &now);
        wall_end = (double)(now.tv_sec - wall_start.tv_sec) + 1e-9 * (double)(now.tv_nsec - wall_start.tv_nsec);
    }
    uart_bridge_service(&uart);           /* what the host can still take */
    if (truth)
        fclose(truth);
    if (opt.link)
        unlink(opt.link);
    fprintf(stderr, "labkit-hil: stopped at t = %.3f s simulated, %.3f s wall (%.2fx real time)"
                    "%s; max lag %.1f ms, %lu re-anchor(s), %lu reset(s), %lu coarse encoder step(s); "
                    "uart %llu bytes out, %llu in, %llu discarded with the port closed, "
                    "max backlog %zu, max unread %zu, waited %lu time(s) %.3f s for the host\n",
            sim_time(avr->cycle), wall_end, wall_end > 0 ? sim_time(avr->cycle) / wall_end : 0.0,
            opt.realtime ? " realtime" : " fast", max_lag * 1e3, re_anchors, resets, enc_multi,
            uart.bytes_out, uart.bytes_in, uart.bytes_discarded, uart.max_pending, uart.max_unread, host_waits,
            host_wait_s);
    uart_bridge_close(&uart);
    return 0;
}
