/* lk_dev.c - see lk_dev.h and firmware/PROTOCOL.md. */
#include "lk_dev.h"
#include "lk_fmt.h"

#include <math.h>

#define TWO_PI 6.28318530718f

static int32_t round_to_int(lk_real x)
{
    return (int32_t)(x >= 0 ? x + 0.5f : x - 0.5f);
}

/* Command a voltage u [V]: clamp to the supply, quantise to PWM counts. */
static void set_u(lk_dev_t *d, lk_real u)
{
    int32_t pwm;
    if (u > d->vsup)
        u = d->vsup;
    else if (u < -d->vsup)
        u = -d->vsup;
    d->u = u;
    pwm = round_to_int(u / d->vsup * (lk_real)d->cfg.pwm_top);
    if (pwm > d->cfg.pwm_top)
        pwm = d->cfg.pwm_top;
    else if (pwm < -d->cfg.pwm_top)
        pwm = -d->cfg.pwm_top;
    d->pwm = (int16_t)pwm;
}

int32_t lk_dev_pwm_mV(const lk_dev_t *d, int16_t pwm)
{
    int32_t num = (int32_t)pwm * d->cfg.vsup_mV;
    int32_t half = d->cfg.pwm_top / 2;
    return (num >= 0 ? num + half : num - half) / d->cfg.pwm_top;
}

int16_t lk_dev_pwm(const lk_dev_t *d)
{
    return d->pwm;
}

void lk_dev_init(lk_dev_t *d, const lk_config_t *cfg)
{
    d->cfg = *cfg;
    d->vsup = (lk_real)cfg->vsup_mV / 1000.0f;
    d->ts_ms = LK_TS_DEFAULT_MS;
    d->wd_ms = LK_WD_DEFAULT_MS;
    d->streaming = 0;
    lk_pi_init(&d->pi, 0, 0, LK_AW_NONE, 0, -d->vsup, d->vsup);
    d->mode = LK_MODE_OPEN;
    d->u = 0;
    d->pwm = 0;
    d->sp = 0;
    lk_pos_init(&d->pos);
    d->pos_sp = 0;
    d->sin_off = d->sin_amp = d->sin_f0 = d->sin_f1 = d->sin_dur = d->sin_f = d->sin_phase = 0;
    d->sin_k = 0;
    d->bumpless = 0;
    d->fault = LK_FAULT_NONE;
    d->wd_armed = 0;
    d->last_ok_ms = 0;
    d->nsf_ticks = 0;
    d->now_ms = 0;
    d->last_sample_ms = 0;
    d->seq = 0;
    d->resync = 1;
    d->count_offset = 0;
    d->counts = 0;
    d->counts_prev = 0;
    d->zero_req = 0;
    d->y = 0;
}

static void latch_fault(lk_dev_t *d, uint8_t fault)
{
    d->fault = fault;
    d->mode = LK_MODE_OPEN;
    d->sp = 0;
    d->bumpless = 0;
    d->pi.integral = 0;
    set_u(d, 0);
}

static uint8_t reply_err(uint8_t err, char *reply, uint8_t cap)
{
    lk_w_t w;
    lk_w_init(&w, reply, cap);
    lk_w_str(&w, LK_STR("ERR "));
    lk_w_uint(&w, lk_err_code(err));
    lk_w_char(&w, ' ');
    lk_w_str(&w, lk_err_text(err));
    return 1;
}

uint8_t lk_dev_toolong(lk_dev_t *d, char *reply, uint8_t cap)
{
    (void)d;
    return reply_err(LK_E_LONG, reply, cap);
}

uint8_t lk_dev_apply(lk_dev_t *d, const lk_cmd_t *cmd, char *reply, uint8_t cap)
{
    lk_w_t w;
    if (cmd->err != LK_E_OK)
        return reply_err(cmd->err, reply, cap);
    if (cmd->kind == LK_CMD_NONE)
        return 0;                         /* blank line: no reply */
    if (cmd->kind == LK_CMD_SINE && (cmd->f0 > 500.0f / (lk_real)d->ts_ms ||
                                     cmd->f1 > 500.0f / (lk_real)d->ts_ms))
        return reply_err(LK_E_NYQ, reply, cap);
    if ((cmd->kind == LK_CMD_V || cmd->kind == LK_CMD_SP || cmd->kind == LK_CMD_POS ||
         cmd->kind == LK_CMD_SINE) && d->fault != LK_FAULT_NONE)
        return reply_err(LK_E_FAULT, reply, cap);

    lk_w_init(&w, reply, cap);
    lk_w_str(&w, LK_STR("OK "));
    switch (cmd->kind) {
    case LK_CMD_ID:
        lk_w_str(&w, LK_STR("ID labkit-motor " LK_FW_VERSION " drv="));
        lk_w_str(&w, d->cfg.driver);
        lk_w_str(&w, LK_STR(" cpr="));
        lk_w_uint(&w, d->cfg.cpr);
        lk_w_str(&w, LK_STR(" vsup="));
        lk_w_int(&w, d->cfg.vsup_mV);
        lk_w_str(&w, LK_STR(" ts="));
        lk_w_uint(&w, d->ts_ms);
        lk_w_str(&w, LK_STR(" wd="));
        lk_w_uint(&w, d->wd_ms);
        break;
    case LK_CMD_PING:
        lk_w_str(&w, LK_STR("PING"));
        break;
    case LK_CMD_V:
        d->mode = LK_MODE_OPEN;
        d->sp = 0;
        d->bumpless = 0;
        set_u(d, cmd->x);
        lk_w_str(&w, LK_STR("V "));
        lk_w_int(&w, lk_dev_pwm_mV(d, d->pwm));
        break;
    case LK_CMD_TS:
        d->ts_ms = (uint16_t)cmd->n;
        d->resync = 1;
        lk_w_str(&w, LK_STR("TS "));
        lk_w_uint(&w, d->ts_ms);
        break;
    case LK_CMD_PI:
        lk_pi_set_gains(&d->pi, cmd->kc, cmd->ti, cmd->mode, cmd->tt);
        lk_w_str(&w, LK_STR("PI"));
        break;
    case LK_CMD_SP:
        d->sp = cmd->x;
        if (d->mode != LK_MODE_CLOSED) {
            d->mode = LK_MODE_CLOSED;
            d->bumpless = 1;              /* from the present voltage */
        }
        lk_w_str(&w, LK_STR("SP "));
        lk_w_int(&w, round_to_int(cmd->x * 1000.0f));
        break;
    case LK_CMD_PP:
        lk_pos_set_pid(&d->pos, cmd->kc, cmd->ti, cmd->tt, cmd->db);
        lk_w_str(&w, LK_STR("PP"));
        break;
    case LK_CMD_PC:
        lk_pos_set_cascade(&d->pos, cmd->kc, cmd->x, cmd->db, cmd->ti);
        lk_w_str(&w, LK_STR("PC"));
        break;
    case LK_CMD_POS:
        d->pos_sp = cmd->n;
        if (d->mode != LK_MODE_POS) {
            d->mode = LK_MODE_POS;
            d->sp = 0;
            d->bumpless = 0;
            lk_pos_reset(&d->pos, &d->pi);   /* from rest: no integral, no history */
        }
        lk_w_str(&w, LK_STR("POS "));
        lk_w_int(&w, cmd->n);
        break;
    case LK_CMD_SINE:
        d->mode = LK_MODE_SINE;
        d->sp = 0;
        d->bumpless = 0;
        d->sin_off = cmd->off;
        d->sin_amp = cmd->amp;
        d->sin_f0 = d->sin_f = cmd->f0;
        d->sin_f1 = cmd->dur > 0 ? cmd->f1 : cmd->f0;
        d->sin_dur = cmd->dur;
        d->sin_phase = 0;
        d->sin_k = 0;
        set_u(d, cmd->off);               /* sin(0): the offset until the next sample */
        lk_w_str(&w, LK_STR("SINE"));
        break;
    case LK_CMD_STREAM:
        d->streaming = (uint8_t)cmd->n;
        lk_w_str(&w, cmd->n ? LK_STR("STREAM 1") : LK_STR("STREAM 0"));
        break;
    case LK_CMD_STOP:
        d->mode = LK_MODE_OPEN;
        d->sp = 0;
        d->bumpless = 0;
        set_u(d, 0);
        lk_w_str(&w, LK_STR("STOP"));
        break;
    case LK_CMD_WD:
        d->wd_ms = (uint16_t)cmd->n;
        lk_w_str(&w, LK_STR("WD "));
        lk_w_uint(&w, d->wd_ms);
        break;
    case LK_CMD_CLR:
        d->fault = LK_FAULT_NONE;         /* motor stays at 0 V until V or SP */
        d->nsf_ticks = 0;
        lk_w_str(&w, LK_STR("CLR"));
        break;
    case LK_CMD_ZERO:
        d->zero_req = 1;
        lk_w_str(&w, LK_STR("ZERO"));
        break;
    default:
        return reply_err(LK_E_UNKNOWN, reply, cap);   /* not reached */
    }
    d->last_ok_ms = d->now_ms;            /* feeds the watchdog */
    d->wd_armed = 1;
    return 1;
}

uint8_t lk_dev_line(lk_dev_t *d, const char *line, uint8_t len, char *reply, uint8_t cap)
{
    lk_cmd_t cmd;
    lk_parse(line, len, &cmd);
    return lk_dev_apply(d, &cmd, reply, cap);
}

uint8_t lk_dev_tick(lk_dev_t *d, uint32_t raw_counts, int32_t i_abs_mA, uint8_t nsf_low,
                    lk_sample_t *sample)
{
    uint8_t flags = 0;
    int32_t counts;

    d->now_ms++;
    counts = (int32_t)(raw_counts - d->count_offset);
    if (d->zero_req) {
        /* keep the speed estimate continuous across the re-zeroing */
        d->counts_prev = (int32_t)((uint32_t)d->counts_prev - (uint32_t)counts);
        d->count_offset = raw_counts;
        counts = 0;
        d->zero_req = 0;
    }
    d->counts = counts;

    /* driver fault: nSF low (debounced) -> 0 V, fault 2 */
    if (nsf_low) {
        if (d->nsf_ticks < 255)
            d->nsf_ticks++;
    } else {
        d->nsf_ticks = 0;
    }
    if (d->nsf_ticks >= LK_NSF_DEBOUNCE_TICKS && d->fault != LK_FAULT_DRIVER) {
        latch_fault(d, LK_FAULT_DRIVER);
        flags |= LK_TICK_FAULT;
    }
    /* watchdog: no line answered OK for wd_ms -> 0 V, fault 1 */
    if (d->wd_armed && d->fault == LK_FAULT_NONE &&
        (uint32_t)(d->now_ms - d->last_ok_ms) >= d->wd_ms) {
        latch_fault(d, LK_FAULT_WATCHDOG);
        flags |= LK_TICK_FAULT;
    }

    if (d->resync) {
        d->resync = 0;
        d->last_sample_ms = d->now_ms;
        d->counts_prev = counts;
    } else if ((uint32_t)(d->now_ms - d->last_sample_ms) >= d->ts_ms) {
        lk_real ts = (lk_real)d->ts_ms * 0.001f;
        int32_t dc = (int32_t)((uint32_t)counts - (uint32_t)d->counts_prev);
        d->last_sample_ms = d->now_ms;
        d->counts_prev = counts;
        /* speed over the period [rad/s] */
        d->y = (lk_real)dc * (TWO_PI / (lk_real)d->cfg.cpr) / ts;
        if (d->mode == LK_MODE_CLOSED) {
            if (d->bumpless) {
                lk_real u0 = (lk_real)lk_dev_pwm_mV(d, d->pwm) * 0.001f;
                lk_pi_bumpless(&d->pi, u0, d->sp - d->y);
                d->bumpless = 0;
            }
            set_u(d, lk_pi_update(&d->pi, d->sp, d->y, ts));
        } else if (d->mode == LK_MODE_POS) {
            set_u(d, lk_pos_update(&d->pos, &d->pi, d->pos_sp, counts, TWO_PI / (lk_real)d->cfg.cpr, ts,
                                   -d->vsup, d->vsup));
        } else if (d->mode == LK_MODE_SINE) {
            lk_real frac;
            d->sin_k++;
            frac = d->sin_dur > 0 ? (lk_real)d->sin_k * ts / d->sin_dur : 0;
            d->sin_f = d->sin_f0 + (d->sin_f1 - d->sin_f0) * (frac < 1 ? frac : 1);
            d->sin_phase += d->sin_f * ts;      /* <= 0.5 cycle per period (Nyquist) */
            if (d->sin_phase >= 1)
                d->sin_phase -= 1;
            set_u(d, d->sin_off + d->sin_amp * sinf(TWO_PI * d->sin_phase));
        }
        if (d->streaming) {
            sample->seq = d->seq++;
            sample->t_ms = d->now_ms;
            sample->counts = counts;
            sample->u_mV = lk_dev_pwm_mV(d, d->pwm);
            sample->i_mA = d->pwm < 0 ? -i_abs_mA : i_abs_mA;
            sample->sp_mrad_s = d->mode == LK_MODE_CLOSED ? round_to_int(d->sp * 1000.0f)
                              : d->mode == LK_MODE_POS ? d->pos_sp * 1000
                              : d->mode == LK_MODE_SINE ? round_to_int(d->sin_f * 1000.0f) : 0;
            sample->fault = d->fault;
            flags |= LK_TICK_SAMPLE;
        }
    }
    return flags;
}

void lk_format_sample(const lk_sample_t *s, char *buf, uint8_t cap)
{
    lk_w_t w;
    lk_w_init(&w, buf, cap);
    lk_w_str(&w, LK_STR("D "));
    lk_w_uint(&w, s->seq);
    lk_w_char(&w, ' ');
    lk_w_uint(&w, s->t_ms);
    lk_w_char(&w, ' ');
    lk_w_int(&w, s->counts);
    lk_w_char(&w, ' ');
    lk_w_int(&w, s->u_mV);
    lk_w_char(&w, ' ');
    lk_w_int(&w, s->i_mA);
    lk_w_char(&w, ' ');
    lk_w_int(&w, s->sp_mrad_s);
    lk_w_char(&w, ' ');
    lk_w_uint(&w, s->fault);
}

void lk_format_fault(uint8_t fault, char *buf, uint8_t cap)
{
    lk_w_t w;
    lk_w_init(&w, buf, cap);
    lk_w_str(&w, fault == LK_FAULT_DRIVER ? LK_STR("F 2 driver") : LK_STR("F 1 watchdog"));
}

void lk_format_banner(char *buf, uint8_t cap)
{
    lk_w_t w;
    lk_w_init(&w, buf, cap);
    lk_w_str(&w, LK_STR("# labkit-motor " LK_FW_VERSION " ready"));
}
