/*
 * lk_parse.h - parses one command line of protocol v1 into a command.
 *
 * Pure function of the line: no state, no actuation. The device applies a
 * command only when the whole line parsed (lk_dev.c), so a malformed line can
 * never change the motor's voltage.
 *
 * Grammar (firmware/PROTOCOL.md): tokens separated by one or more spaces;
 * only printable ASCII (0x20-0x7E); command names upper case; numbers
 * [+-]?(digits[.[digits]] | .digits), no exponent, inf or nan, at most 9
 * integer digits after leading zeros (|x| < 1e9);
 * integers [+-]?digits.
 */
#ifndef LK_PARSE_H
#define LK_PARSE_H

#include <stdint.h>
#include "lk_port.h"

#ifdef __cplusplus
extern "C" {
#endif

enum {
    LK_CMD_NONE = 0,   /* blank line: ignored, no reply */
    LK_CMD_ID, LK_CMD_PING, LK_CMD_V, LK_CMD_TS, LK_CMD_PI, LK_CMD_SP,
    LK_CMD_STREAM, LK_CMD_STOP, LK_CMD_WD, LK_CMD_CLR, LK_CMD_ZERO,
    LK_CMD_POS, LK_CMD_PP, LK_CMD_PC, LK_CMD_SINE   /* protocol 1.1 */
};

/* Error replies: code (the number after ERR) and text. */
enum {
    LK_E_OK = 0,
    LK_E_CHAR,      /* 1 bad character */
    LK_E_UNKNOWN,   /* 1 unknown command */
    LK_E_ARGC,      /* 2 wrong argument count */
    LK_E_NUM,       /* 2 bad number */
    LK_E_INT,       /* 2 not an integer */
    LK_E_MODE,      /* 2 bad anti-windup mode */
    LK_E_HUGE,      /* 3 number too large */
    LK_E_TS,        /* 3 TS range */
    LK_E_WD,        /* 3 WD range */
    LK_E_STREAM,    /* 3 STREAM range */
    LK_E_KC,        /* 3 kc range */
    LK_E_TI,        /* 3 ti range */
    LK_E_TT,        /* 3 tt range */
    LK_E_SP,        /* 3 SP range */
    LK_E_KP,        /* 3 kp range (PP, PC) */
    LK_E_TD,        /* 3 td range */
    LK_E_DB,        /* 3 dead band range */
    LK_E_WMAX,      /* 3 wmax range */
    LK_E_FF,        /* 3 feedforward range */
    LK_E_POS,       /* 3 POS range */
    LK_E_AMP,       /* 3 SINE offset/amplitude range */
    LK_E_FREQ,      /* 3 SINE frequency range */
    LK_E_DUR,       /* 3 SINE chirp duration range */
    LK_E_NYQ,       /* 3 SINE frequency above the Nyquist limit of TS (checked by the device) */
    LK_E_LONG,      /* 4 line too long */
    LK_E_FAULT,     /* 5 fault latched */
    LK_E_COUNT
};

/* Limits of the arguments (PROTOCOL.md, "Commands"). */
#define LK_TS_MIN_MS 1
#define LK_TS_MAX_MS 1000
#define LK_WD_MIN_MS 50
#define LK_WD_MAX_MS 5000
#define LK_KC_MAX 1000.0f     /* [V/(rad/s)] */
#define LK_TI_MAX 1000.0f     /* [s] */
#define LK_TT_MAX 1000.0f     /* [s] */
#define LK_SP_MAX 1000.0f     /* [rad/s] */
#define LK_KP_MAX 1000.0f     /* PP [V/rad], PC [1/s] */
#define LK_TD_MAX 1000.0f     /* [s] */
#define LK_DB_MAX 1000        /* [counts] */
#define LK_WMAX_MAX 1000.0f   /* [rad/s] */
#define LK_POS_MAX 1000000L   /* [counts] */
#define LK_AMP_MAX 1000.0f    /* [V]; the output is clamped to the supply */
#define LK_FREQ_MAX 500.0f    /* [Hz]: the Nyquist limit at TS 1 ms */
#define LK_DUR_MAX 1000.0f    /* [s] */

typedef struct {
    uint8_t kind;      /* LK_CMD_* */
    uint8_t err;       /* LK_E_*; LK_E_OK when the line is a valid command */
    lk_real x;         /* V: volts; SP: rad/s */
    int32_t n;         /* TS, WD: ms; STREAM: 0/1 */
    lk_real kc, ti, tt;  /* PI: [V/(rad/s)], [s], [s] (tt = 0: default);
                            PP: kp [V/rad], ti [s], tt = td [s]; PC: kc = kp [1/s], x = wmax [rad/s],
                            ti = ff [0..1] */
    uint8_t mode;      /* PI: LK_AW_* */
    int32_t db;        /* PP, PC: dead band [counts]; POS: n is the setpoint [counts] */
    lk_real off, amp, f0, f1, dur;  /* SINE: [V], [V], [Hz], [Hz] (0: no chirp), [s] */
} lk_cmd_t;

/** Parse line[0..len). Returns cmd->err (LK_E_OK for a valid command or a blank line). */
uint8_t lk_parse(const char *line, uint8_t len, lk_cmd_t *cmd);

/** The ERR code (1..5) of an error. */
uint8_t lk_err_code(uint8_t err);

/** The text of an error (a LK_STR string: flash on the AVR). */
const char *lk_err_text(uint8_t err);

#ifdef __cplusplus
}
#endif
#endif
