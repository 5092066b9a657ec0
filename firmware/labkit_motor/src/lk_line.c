/* lk_line.c - see lk_line.h. */
#include "lk_line.h"

void lk_line_init(lk_line_t *lb)
{
    lb->len = 0;
    lb->overflow = 0;
    lb->line_len = 0;
    lb->buf[0] = '\0';
}

uint8_t lk_line_feed(lk_line_t *lb, uint8_t byte)
{
    if (byte == '\n') {
        uint8_t was_overflow = lb->overflow;
        uint8_t len = lb->len;
        lb->len = 0;
        lb->overflow = 0;
        if (was_overflow)
            return LK_LINE_TOOLONG;
        if (len > 0 && lb->buf[len - 1] == '\r')
            len--;                      /* "\r\n" terminator */
        if (len > LK_LINE_MAX)
            return LK_LINE_TOOLONG;     /* 64 characters and no '\r' */
        lb->buf[len] = '\0';
        lb->line_len = len;             /* valid until the next feed */
        return LK_LINE_READY;
    }
    if (lb->overflow)
        return LK_LINE_NONE;            /* discarding up to the next '\n' */
    if (lb->len >= LK_LINE_MAX + 1) {   /* keeps room for one '\r' */
        lb->overflow = 1;
        return LK_LINE_NONE;
    }
    lb->buf[lb->len++] = (char)byte;
    return LK_LINE_NONE;
}
