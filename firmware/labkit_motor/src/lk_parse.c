/* lk_parse.c - see lk_parse.h. */
#include "lk_parse.h"
#include "lk_pi.h"

#define MAX_TOKENS 6   /* PI has 5; one more tells "too many" */

typedef struct {
    const char *s;
    uint8_t n;
} tok_t;

uint8_t lk_err_code(uint8_t err)
{
    switch (err) {
    case LK_E_CHAR: case LK_E_UNKNOWN: return 1;
    case LK_E_ARGC: case LK_E_NUM: case LK_E_INT: case LK_E_MODE: return 2;
    case LK_E_LONG: return 4;
    case LK_E_FAULT: return 5;
    case LK_E_OK: return 0;
    default: return 3;
    }
}

const char *lk_err_text(uint8_t err)
{
    switch (err) {
    case LK_E_CHAR: return LK_STR("bad character");
    case LK_E_UNKNOWN: return LK_STR("unknown command");
    case LK_E_ARGC: return LK_STR("wrong argument count");
    case LK_E_NUM: return LK_STR("bad number");
    case LK_E_INT: return LK_STR("not an integer");
    case LK_E_MODE: return LK_STR("mode must be none, conditional or backcalc");
    case LK_E_HUGE: return LK_STR("number too large");
    case LK_E_TS: return LK_STR("TS must be 1..1000 ms");
    case LK_E_WD: return LK_STR("WD must be 50..5000 ms");
    case LK_E_STREAM: return LK_STR("STREAM must be 0 or 1");
    case LK_E_KC: return LK_STR("kc must be > 0 and <= 1000");
    case LK_E_TI: return LK_STR("ti must be 0..1000 s");
    case LK_E_TT: return LK_STR("tt must be > 0 and <= 1000 s");
    case LK_E_SP: return LK_STR("SP must be -1000..1000 rad/s");
    case LK_E_KP: return LK_STR("kp must be > 0 and <= 1000");
    case LK_E_TD: return LK_STR("td must be 0..1000 s");
    case LK_E_DB: return LK_STR("db must be 0..1000 counts");
    case LK_E_WMAX: return LK_STR("wmax must be > 0 and <= 1000 rad/s");
    case LK_E_FF: return LK_STR("ff must be 0..1");
    case LK_E_POS: return LK_STR("POS must be -1000000..1000000 counts");
    case LK_E_AMP: return LK_STR("offset must be -1000..1000 V, amplitude 0..1000 V");
    case LK_E_FREQ: return LK_STR("f must be > 0 and <= 500 Hz");
    case LK_E_DUR: return LK_STR("T must be > 0 and <= 1000 s");
    case LK_E_NYQ: return LK_STR("f must be <= 500/TS Hz (Nyquist)");
    case LK_E_LONG: return LK_STR("line too long");
    case LK_E_FAULT: return LK_STR("fault latched, send CLR");
    default: return LK_STR("");
    }
}

/* token == flash string? */
static uint8_t tok_is(const tok_t *t, const char *flash_s)
{
    uint8_t k;
    for (k = 0; k < t->n; k++) {
        char c = lk_flash_byte(flash_s + k);
        if (c == '\0' || c != t->s[k])
            return 0;
    }
    return lk_flash_byte(flash_s + t->n) == '\0';
}

static uint8_t is_digit(char c)
{
    return c >= '0' && c <= '9';
}

/*
 * [+-]?(D+(.D*)? | .D+) -> *out. Returns LK_E_OK, LK_E_NUM (syntax) or
 * LK_E_HUGE (more than 9 integer digits after leading zeros, i.e. |x| >= 1e9).
 * Up to 9 significant digits are used (more than a float holds).
 */
static uint8_t parse_real(const tok_t *t, lk_real *out)
{
    static const lk_real pow10[10] = {1e0f, 1e1f, 1e2f, 1e3f, 1e4f, 1e5f, 1e6f, 1e7f, 1e8f, 1e9f};
    uint8_t k = 0, neg = 0, int_digits = 0, frac_digits = 0, sig = 0, used_frac = 0;
    uint8_t int_sig = 0;  /* significant (non-leading-zero) integer digits */
    uint32_t mant = 0;
    lk_real v;

    if (k < t->n && (t->s[k] == '+' || t->s[k] == '-')) {
        neg = t->s[k] == '-';
        k++;
    }
    for (; k < t->n && is_digit(t->s[k]); k++) {
        int_digits++;
        if (mant == 0 && t->s[k] == '0')
            continue;            /* leading zero */
        int_sig++;
        if (sig < 9) {
            mant = mant * 10u + (uint32_t)(t->s[k] - '0');
            sig++;
        }
    }
    if (k < t->n && t->s[k] == '.') {
        k++;
        for (; k < t->n && is_digit(t->s[k]); k++) {
            frac_digits++;
            if (mant == 0 && t->s[k] == '0') {
                if (used_frac < 9)   /* leading fractional zero: shift only */
                    used_frac++;
                continue;
            }
            if (sig < 9 && used_frac < 9) {
                mant = mant * 10u + (uint32_t)(t->s[k] - '0');
                sig++;
                used_frac++;
            }
        }
    }
    if (k != t->n || int_digits + frac_digits == 0)
        return LK_E_NUM;
    if (int_sig > 9)
        return LK_E_HUGE;       /* |x| >= 1e9 */
    /* int_sig <= 9: every integer digit went into mant, so |x| < 1e9 */
    v = (lk_real)mant / pow10[used_frac];
    *out = neg ? -v : v;
    return LK_E_OK;
}

/* [+-]?D+ -> *out. LK_E_INT if it has a fraction, LK_E_NUM if not a number at all. */
static uint8_t parse_int(const tok_t *t, int32_t *out)
{
    uint8_t k = 0, neg = 0, digits = 0, sig = 0;
    int32_t v = 0;
    lk_real dummy;

    if (k < t->n && (t->s[k] == '+' || t->s[k] == '-')) {
        neg = t->s[k] == '-';
        k++;
    }
    for (; k < t->n && is_digit(t->s[k]); k++) {
        digits++;
        if (v == 0 && t->s[k] == '0')
            continue;
        if (++sig > 9)
            break;
        v = v * 10 + (t->s[k] - '0');
    }
    if (sig > 9) {
        uint8_t e = parse_real(t, &dummy);     /* tell syntax errors from size */
        if (e != LK_E_OK && e != LK_E_HUGE)
            return e;
        for (; k < t->n && is_digit(t->s[k]); k++)
            ;
        return k == t->n ? LK_E_HUGE : LK_E_INT;
    }
    if (k == t->n && digits > 0) {
        *out = neg ? -v : v;
        return LK_E_OK;
    }
    /* not an integer: a real number with a fraction, or garbage */
    {
        uint8_t e = parse_real(t, &dummy);
        return e == LK_E_OK ? LK_E_INT : e;
    }
}

static uint8_t fail(lk_cmd_t *cmd, uint8_t err)
{
    cmd->err = err;
    return err;
}

uint8_t lk_parse(const char *line, uint8_t len, lk_cmd_t *cmd)
{
    tok_t tok[MAX_TOKENS];
    uint8_t ntok = 0, k = 0, nargs;
    uint8_t e;

    cmd->kind = LK_CMD_NONE;
    cmd->err = LK_E_OK;
    cmd->x = 0;
    cmd->n = 0;
    cmd->kc = cmd->ti = cmd->tt = 0;
    cmd->mode = LK_AW_NONE;
    cmd->db = 0;
    cmd->off = cmd->amp = cmd->f0 = cmd->f1 = cmd->dur = 0;

    for (k = 0; k < len; k++) {
        unsigned char c = (unsigned char)line[k];
        if (c < 0x20 || c > 0x7E)
            return fail(cmd, LK_E_CHAR);
    }
    k = 0;
    while (k < len) {
        while (k < len && line[k] == ' ')
            k++;
        if (k >= len)
            break;
        if (ntok == MAX_TOKENS) {
            ntok++;            /* "too many"; the rest is not needed */
            break;
        }
        tok[ntok].s = line + k;
        tok[ntok].n = 0;
        while (k < len && line[k] != ' ') {
            k++;
            tok[ntok].n++;
        }
        ntok++;
    }
    if (ntok == 0)
        return LK_E_OK;        /* blank line */
    nargs = (uint8_t)(ntok - 1);

    if (tok_is(&tok[0], LK_STR("ID")) || tok_is(&tok[0], LK_STR("PING")) ||
        tok_is(&tok[0], LK_STR("STOP")) || tok_is(&tok[0], LK_STR("CLR")) ||
        tok_is(&tok[0], LK_STR("ZERO"))) {
        if (tok_is(&tok[0], LK_STR("ID"))) cmd->kind = LK_CMD_ID;
        else if (tok_is(&tok[0], LK_STR("PING"))) cmd->kind = LK_CMD_PING;
        else if (tok_is(&tok[0], LK_STR("STOP"))) cmd->kind = LK_CMD_STOP;
        else if (tok_is(&tok[0], LK_STR("CLR"))) cmd->kind = LK_CMD_CLR;
        else cmd->kind = LK_CMD_ZERO;
        if (nargs != 0)
            return fail(cmd, LK_E_ARGC);
        return LK_E_OK;
    }
    if (tok_is(&tok[0], LK_STR("V")) || tok_is(&tok[0], LK_STR("SP"))) {
        cmd->kind = tok_is(&tok[0], LK_STR("V")) ? LK_CMD_V : LK_CMD_SP;
        if (nargs != 1)
            return fail(cmd, LK_E_ARGC);
        if ((e = parse_real(&tok[1], &cmd->x)) != LK_E_OK)
            return fail(cmd, e);
        if (cmd->kind == LK_CMD_SP && (cmd->x > LK_SP_MAX || cmd->x < -LK_SP_MAX))
            return fail(cmd, LK_E_SP);
        return LK_E_OK;     /* V is clamped to the supply by the device */
    }
    if (tok_is(&tok[0], LK_STR("TS")) || tok_is(&tok[0], LK_STR("WD")) ||
        tok_is(&tok[0], LK_STR("STREAM"))) {
        if (tok_is(&tok[0], LK_STR("TS"))) cmd->kind = LK_CMD_TS;
        else if (tok_is(&tok[0], LK_STR("WD"))) cmd->kind = LK_CMD_WD;
        else cmd->kind = LK_CMD_STREAM;
        if (nargs != 1)
            return fail(cmd, LK_E_ARGC);
        if ((e = parse_int(&tok[1], &cmd->n)) != LK_E_OK)
            return fail(cmd, e);
        if (cmd->kind == LK_CMD_TS && (cmd->n < LK_TS_MIN_MS || cmd->n > LK_TS_MAX_MS))
            return fail(cmd, LK_E_TS);
        if (cmd->kind == LK_CMD_WD && (cmd->n < LK_WD_MIN_MS || cmd->n > LK_WD_MAX_MS))
            return fail(cmd, LK_E_WD);
        if (cmd->kind == LK_CMD_STREAM && cmd->n != 0 && cmd->n != 1)
            return fail(cmd, LK_E_STREAM);
        return LK_E_OK;
    }
    if (tok_is(&tok[0], LK_STR("PI"))) {
        /* syntax errors (code 2) in any argument win over range errors (code 3) */
        uint8_t ekc, eti, emode = LK_E_OK, ett = LK_E_OK;
        cmd->kind = LK_CMD_PI;
        if (nargs != 3 && nargs != 4)
            return fail(cmd, LK_E_ARGC);
        ekc = parse_real(&tok[1], &cmd->kc);
        eti = parse_real(&tok[2], &cmd->ti);
        if (tok_is(&tok[3], LK_STR("none"))) cmd->mode = LK_AW_NONE;
        else if (tok_is(&tok[3], LK_STR("conditional"))) cmd->mode = LK_AW_CONDITIONAL;
        else if (tok_is(&tok[3], LK_STR("backcalc"))) cmd->mode = LK_AW_BACKCALC;
        else emode = LK_E_MODE;
        if (nargs == 4)
            ett = parse_real(&tok[4], &cmd->tt);
        if (ekc == LK_E_NUM || eti == LK_E_NUM || emode != LK_E_OK || ett == LK_E_NUM)
            return fail(cmd, ekc == LK_E_NUM || eti == LK_E_NUM || ett == LK_E_NUM ? LK_E_NUM : LK_E_MODE);
        if (ekc != LK_E_OK || eti != LK_E_OK || ett != LK_E_OK)
            return fail(cmd, LK_E_HUGE);
        if (!(cmd->kc > 0) || cmd->kc > LK_KC_MAX)
            return fail(cmd, LK_E_KC);
        if (cmd->ti < 0 || cmd->ti > LK_TI_MAX)
            return fail(cmd, LK_E_TI);
        if (nargs == 4 && (!(cmd->tt > 0) || cmd->tt > LK_TT_MAX))
            return fail(cmd, LK_E_TT);
        return LK_E_OK;
    }
    if (tok_is(&tok[0], LK_STR("POS"))) {
        cmd->kind = LK_CMD_POS;
        if (nargs != 1)
            return fail(cmd, LK_E_ARGC);
        if ((e = parse_int(&tok[1], &cmd->n)) != LK_E_OK)
            return fail(cmd, e);
        if (cmd->n > LK_POS_MAX || cmd->n < -LK_POS_MAX)
            return fail(cmd, LK_E_POS);
        return LK_E_OK;
    }
    if (tok_is(&tok[0], LK_STR("PP")) || tok_is(&tok[0], LK_STR("PC"))) {
        /* PP kp ti td db | PC kp wmax db [ff]: every syntax error (2) before any range error (3) */
        uint8_t pp = tok_is(&tok[0], LK_STR("PP"));
        uint8_t ekp, e2, e3 = LK_E_OK, edb;
        lk_real a2 = 0, a3 = 0;
        cmd->kind = pp ? LK_CMD_PP : LK_CMD_PC;
        if (pp ? nargs != 4 : (nargs != 3 && nargs != 4))
            return fail(cmd, LK_E_ARGC);
        ekp = parse_real(&tok[1], &cmd->kc);
        e2 = parse_real(&tok[2], &a2);
        if (pp || nargs == 4)
            e3 = parse_real(&tok[pp ? 3 : 4], &a3);
        edb = parse_int(&tok[pp ? 4 : 3], &cmd->db);
        if (ekp == LK_E_NUM || e2 == LK_E_NUM || e3 == LK_E_NUM || edb == LK_E_NUM || edb == LK_E_INT)
            return fail(cmd, edb == LK_E_INT && ekp != LK_E_NUM && e2 != LK_E_NUM && e3 != LK_E_NUM
                             ? LK_E_INT : LK_E_NUM);
        if (ekp != LK_E_OK || e2 != LK_E_OK || e3 != LK_E_OK || edb != LK_E_OK)
            return fail(cmd, LK_E_HUGE);
        if (!(cmd->kc > 0) || cmd->kc > LK_KP_MAX)
            return fail(cmd, LK_E_KP);
        if (pp) {
            cmd->ti = a2;
            cmd->tt = a3;
            if (cmd->ti < 0 || cmd->ti > LK_TI_MAX)
                return fail(cmd, LK_E_TI);
            if (cmd->tt < 0 || cmd->tt > LK_TD_MAX)
                return fail(cmd, LK_E_TD);
        } else {
            cmd->x = a2;
            cmd->ti = a3;
            if (!(cmd->x > 0) || cmd->x > LK_WMAX_MAX)
                return fail(cmd, LK_E_WMAX);
        }
        if (cmd->db < 0 || cmd->db > LK_DB_MAX)
            return fail(cmd, LK_E_DB);
        if (!pp && (cmd->ti < 0 || cmd->ti > 1))
            return fail(cmd, LK_E_FF);
        return LK_E_OK;
    }
    if (tok_is(&tok[0], LK_STR("SINE"))) {
        /* SINE off amp f [f1 T] */
        lk_real v[5] = {0, 0, 0, 0, 0};
        uint8_t ek[5] = {LK_E_OK, LK_E_OK, LK_E_OK, LK_E_OK, LK_E_OK}, j, huge = 0;
        cmd->kind = LK_CMD_SINE;
        if (nargs != 3 && nargs != 5)
            return fail(cmd, LK_E_ARGC);
        for (j = 0; j < nargs; j++) {
            ek[j] = parse_real(&tok[1 + j], &v[j]);
            if (ek[j] == LK_E_NUM)
                return fail(cmd, LK_E_NUM);
            huge |= ek[j] == LK_E_HUGE;
        }
        if (huge)
            return fail(cmd, LK_E_HUGE);
        cmd->off = v[0];
        cmd->amp = v[1];
        cmd->f0 = v[2];
        cmd->f1 = v[3];
        cmd->dur = v[4];
        if (cmd->off < -LK_AMP_MAX || cmd->off > LK_AMP_MAX || cmd->amp < 0 || cmd->amp > LK_AMP_MAX)
            return fail(cmd, LK_E_AMP);
        if (!(cmd->f0 > 0) || cmd->f0 > LK_FREQ_MAX || (nargs == 5 && (!(cmd->f1 > 0) || cmd->f1 > LK_FREQ_MAX)))
            return fail(cmd, LK_E_FREQ);
        if (nargs == 5 && (!(cmd->dur > 0) || cmd->dur > LK_DUR_MAX))
            return fail(cmd, LK_E_DUR);
        return LK_E_OK;
    }
    return fail(cmd, LK_E_UNKNOWN);
}
