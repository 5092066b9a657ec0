/* lk_fmt.h - bounded text writer for reply and sample lines (no printf). */
#ifndef LK_FMT_H
#define LK_FMT_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    char *buf;      /* destination; always NUL terminated */
    uint8_t len;    /* characters written */
    uint8_t cap;    /* size of buf including the NUL */
} lk_w_t;

void lk_w_init(lk_w_t *w, char *buf, uint8_t cap);
void lk_w_char(lk_w_t *w, char c);
/** Append a string made with LK_STR() (flash on the AVR). */
void lk_w_str(lk_w_t *w, const char *flash_s);
/** Append a string in RAM. */
void lk_w_ram(lk_w_t *w, const char *s);
void lk_w_uint(lk_w_t *w, uint32_t v);
void lk_w_int(lk_w_t *w, int32_t v);

#ifdef __cplusplus
}
#endif
#endif
