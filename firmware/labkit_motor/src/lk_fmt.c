/* lk_fmt.c - see lk_fmt.h. Output is truncated (never overrun) when full. */
#include "lk_fmt.h"
#include "lk_port.h"

void lk_w_init(lk_w_t *w, char *buf, uint8_t cap)
{
    w->buf = buf;
    w->len = 0;
    w->cap = cap;
    if (cap)
        buf[0] = '\0';
}

void lk_w_char(lk_w_t *w, char c)
{
    if (w->len + 1 < w->cap) {
        w->buf[w->len++] = c;
        w->buf[w->len] = '\0';
    }
}

void lk_w_str(lk_w_t *w, const char *flash_s)
{
    char c;
    while ((c = lk_flash_byte(flash_s)) != '\0') {
        lk_w_char(w, c);
        flash_s++;
    }
}

void lk_w_ram(lk_w_t *w, const char *s)
{
    while (*s)
        lk_w_char(w, *s++);
}

void lk_w_uint(lk_w_t *w, uint32_t v)
{
    char tmp[10];
    uint8_t n = 0;
    do {
        tmp[n++] = (char)('0' + (v % 10u));
        v /= 10u;
    } while (v);
    while (n)
        lk_w_char(w, tmp[--n]);
}

void lk_w_int(lk_w_t *w, int32_t v)
{
    if (v < 0) {
        lk_w_char(w, '-');
        lk_w_uint(w, (uint32_t)0 - (uint32_t)v);   /* also right for INT32_MIN */
    } else {
        lk_w_uint(w, (uint32_t)v);
    }
}
