/*
 * lk_line.h - assembles host->device bytes into command lines (protocol v1).
 *
 * Portable C99, no Arduino or AVR headers: compiled into the sketch and into
 * the host unit tests and fuzzer (firmware/tests/).
 *
 * Rules (firmware/PROTOCOL.md, "Lines"):
 *   - a line ends at '\n'; one '\r' right before it is dropped ("\r\n" accepted);
 *   - at most LK_LINE_MAX content characters (63: 64 including the '\n');
 *     a longer line is discarded up to the next '\n' and reported once as
 *     LK_LINE_TOOLONG when that '\n' arrives.
 */
#ifndef LK_LINE_H
#define LK_LINE_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** Longest accepted line, without the terminator [characters]. */
#define LK_LINE_MAX 63

typedef struct {
    char buf[LK_LINE_MAX + 2];  /* content, room for a '\r' and a NUL */
    uint8_t len;                /* bytes stored so far for the line being received */
    uint8_t line_len;           /* length of the line just completed (LK_LINE_READY) */
    uint8_t overflow;           /* the current line is too long: discard to '\n' */
} lk_line_t;

enum {
    LK_LINE_NONE = 0,   /* no complete line yet */
    LK_LINE_READY = 1,  /* buf[0..len) holds a complete line, NUL terminated */
    LK_LINE_TOOLONG = 2 /* a line longer than LK_LINE_MAX ended: reply ERR 4 */
};

void lk_line_init(lk_line_t *lb);

/**
 * Feed one received byte; returns LK_LINE_NONE, LK_LINE_READY or LK_LINE_TOOLONG.
 * After LK_LINE_READY, buf (NUL terminated) and line_len hold the line until the
 * next call: handle it before feeding the next byte.
 */
uint8_t lk_line_feed(lk_line_t *lb, uint8_t byte);

#ifdef __cplusplus
}
#endif
#endif
