/*
 * lk_port.h - the only platform switch of the portable core.
 *
 * On the AVR, constant strings are kept in flash (the ATmega328P has 2 KB of
 * RAM); on the host they are ordinary strings. LK_STR("x") makes such a string,
 * lk_flash_byte(p) reads one of its bytes.
 */
#ifndef LK_PORT_H
#define LK_PORT_H

#if defined(__AVR__)
#include <avr/pgmspace.h>
#define LK_STR(s) PSTR(s)
#define lk_flash_byte(p) ((char)pgm_read_byte(p))
#else
#define LK_STR(s) (s)
#define lk_flash_byte(p) (*(const char *)(p))
#endif

/** Real numbers are single precision on both targets (avr-gcc's double is float). */
typedef float lk_real;

#endif
