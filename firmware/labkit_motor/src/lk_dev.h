/*
 * lk_dev.h - the device: command handling, 1 kHz control tick, watchdog and
 * fault latching of protocol v1 (firmware/PROTOCOL.md). Portable C99.
 *
 * The sketch (labkit_motor.ino) owns the hardware and calls, in this order of
 * contexts:
 *   - lk_dev_tick() from the 1 kHz timer interrupt, with the raw encoder count,
 *     the measured current magnitude and the nSF status; it then writes
 *     lk_dev_pwm() to the PWM and direction pins;
 *   - lk_parse() from loop() (slow, no lock) and then lk_dev_apply() with
 *     interrupts disabled (fast), for each received line.
 * The host unit tests and the fuzzer call the same functions.
 */
#ifndef LK_DEV_H
#define LK_DEV_H

#include <stdint.h>
#include "lk_port.h"
#include "lk_pi.h"
#include "lk_pos.h"
#include "lk_parse.h"

#ifdef __cplusplus
extern "C" {
#endif

#define LK_FW_VERSION "1.1.0"   /* 1.1: POS, PP, PC, SINE */
#define LK_TS_DEFAULT_MS 50     /* the paper's 50 ms sample time */
#define LK_WD_DEFAULT_MS 500
#define LK_NSF_DEBOUNCE_TICKS 2 /* nSF must read low on 2 consecutive ticks (2 ms) */
#define LK_REPLY_MAX 72         /* longest reply/sample line + NUL [bytes] */

enum { LK_MODE_OPEN = 0, LK_MODE_CLOSED = 1, LK_MODE_POS = 2, LK_MODE_SINE = 3 };
enum { LK_FAULT_NONE = 0, LK_FAULT_WATCHDOG = 1, LK_FAULT_DRIVER = 2 };

/* lk_dev_tick() result flags */
#define LK_TICK_SAMPLE 1u  /* *sample holds a sample line to send */
#define LK_TICK_FAULT 2u   /* a fault latched on this tick: send lk_format_fault(d->fault) */

typedef struct {
    uint32_t seq;       /* sample number, from 0 at boot */
    uint32_t t_ms;      /* device time [ms] */
    int32_t counts;     /* encoder count (360 per output revolution) */
    int32_t u_mV;       /* applied voltage [mV] (duty x supply, signed) */
    int32_t i_mA;       /* motor current [mA], signed by the drive direction */
    int32_t sp_mrad_s;  /* setpoint x 1000: [mrad/s] speed loop, [1/1000 count] position loop,
                           [mHz] sine (the excitation's frequency); 0 in open loop */
    uint8_t fault;      /* LK_FAULT_* */
} lk_sample_t;

typedef struct {
    int32_t vsup_mV;     /* supply voltage the duty cycle refers to [mV] */
    int16_t pwm_top;     /* PWM counts at 100 % duty (timer1 ICR1) */
    uint16_t cpr;        /* encoder counts per output revolution */
    const char *driver;  /* driver name for ID, a LK_STR string */
} lk_config_t;

typedef struct {
    lk_config_t cfg;
    lk_real vsup;          /* [V] */
    /* settings */
    uint16_t ts_ms;        /* sample and controller period [ms] */
    uint16_t wd_ms;        /* watchdog timeout [ms] */
    uint8_t streaming;
    lk_pi_t pi;
    /* actuation */
    uint8_t mode;          /* LK_MODE_* */
    lk_real u;             /* commanded voltage, clamped to the supply [V] */
    int16_t pwm;           /* applied PWM counts, -pwm_top..pwm_top */
    lk_real sp;            /* speed setpoint [rad/s] */
    lk_pos_t pos;          /* position loop (PP, PC) */
    int32_t pos_sp;        /* position setpoint [counts] (POS) */
    lk_real sin_off, sin_amp;   /* SINE offset, amplitude [V] */
    lk_real sin_f0, sin_f1;     /* start and end frequency [Hz] (f1 = f0: a plain sine) */
    lk_real sin_dur;            /* chirp duration [s] (0: none) */
    lk_real sin_f;              /* frequency of the last sample [Hz] */
    lk_real sin_phase;          /* phase [cycles], 0..1 */
    uint32_t sin_k;             /* sample periods since SINE */
    uint8_t bumpless;      /* closed loop entered: initialise I on the next period */
    /* faults and watchdog */
    uint8_t fault;         /* LK_FAULT_* (latched) */
    uint8_t wd_armed;      /* set by the first OK reply after boot */
    uint32_t last_ok_ms;   /* time of the last line answered OK [ms] */
    uint8_t nsf_ticks;     /* consecutive ticks with nSF low */
    /* time and samples */
    uint32_t now_ms;       /* device time: ticks since boot [ms] */
    uint32_t last_sample_ms;
    uint32_t seq;
    uint8_t resync;        /* TS changed: restart the period on the next tick */
    /* encoder */
    uint32_t count_offset; /* raw count at the last ZERO */
    int32_t counts;        /* counts since ZERO, at the last tick */
    int32_t counts_prev;   /* counts at the previous period */
    uint8_t zero_req;      /* ZERO received: re-zero on the next tick */
    lk_real y;             /* last speed estimate [rad/s] */
} lk_dev_t;

void lk_dev_init(lk_dev_t *d, const lk_config_t *cfg);

/**
 * Apply a parsed command at time d->now_ms and write its reply line (without
 * '\n') into reply[cap]. Returns 1 when there is a reply, 0 for a blank line.
 * A command with cmd->err != LK_E_OK changes nothing but the reply.
 */
uint8_t lk_dev_apply(lk_dev_t *d, const lk_cmd_t *cmd, char *reply, uint8_t cap);

/** lk_parse() then lk_dev_apply() (host tests and fuzzer). */
uint8_t lk_dev_line(lk_dev_t *d, const char *line, uint8_t len, char *reply, uint8_t cap);

/** The reply to a line longer than the limit (ERR 4). Changes nothing. */
uint8_t lk_dev_toolong(lk_dev_t *d, char *reply, uint8_t cap);

/**
 * One 1 ms control tick. raw_counts: the encoder counter (wraps); i_abs_mA:
 * measured current magnitude [mA]; nsf_low: driver status flag reads low.
 * Returns LK_TICK_* flags; fills *sample when LK_TICK_SAMPLE is set.
 */
uint8_t lk_dev_tick(lk_dev_t *d, uint32_t raw_counts, int32_t i_abs_mA, uint8_t nsf_low,
                    lk_sample_t *sample);

/** Signed PWM counts to apply now (-pwm_top..pwm_top; negative = reverse). */
int16_t lk_dev_pwm(const lk_dev_t *d);

/** The applied voltage [mV] for PWM counts pwm (duty x supply). */
int32_t lk_dev_pwm_mV(const lk_dev_t *d, int16_t pwm);

void lk_format_sample(const lk_sample_t *s, char *buf, uint8_t cap);
void lk_format_fault(uint8_t fault, char *buf, uint8_t cap);
void lk_format_banner(char *buf, uint8_t cap);

#ifdef __cplusplus
}
#endif
#endif
