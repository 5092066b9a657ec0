/*
 * uart_bridge.h - the simulated AVR's UART on a pseudo-terminal, losing no byte.
 *
 * AVR -> host: every byte the firmware writes to UDR goes into a growable
 * buffer; uart_bridge_service() writes what the pty master takes and keeps the
 * rest. The harness stops the simulation while uart_bridge_pending() is above
 * a threshold and waits (uart_bridge_wait) for the host to read: the simulated
 * board waits for a slow host instead of dropping its output.
 *
 * host -> AVR: uart_bridge_service() reads what the host wrote into a buffer
 * and feeds it into the UART only while the UART says it has room
 * (UART_IRQ_OUT_XON ... UART_IRQ_OUT_XOFF), so no input byte is overrun.
 * Input that arrives while the firmware's receiver is off (during a reset,
 * before Serial.begin()) waits until it is on; a real board would lose it.
 *
 * No program has the port open (never yet, or the host closed it): the output
 * is discarded and counted, as a real board's USB-serial chip does, and the
 * simulation goes on.
 *
 * Single-threaded: the harness calls uart_bridge_service() from its run loop
 * whenever avr->cycle reaches b->due: as soon as the firmware has written a
 * complete line (or UART_BRIDGE_BATCH bytes), as soon as the UART can take
 * input the bridge holds, and otherwise every `poll` seconds of simulated time
 * (for new input and the tail of a line).
 */
#ifndef LABKIT_UART_BRIDGE_H
#define LABKIT_UART_BRIDGE_H

#include <stddef.h>
#include <stdint.h>

#include <sim_avr.h>
#include <sim_irq.h>

typedef struct {
    uint8_t *data;
    size_t head;      /* first byte not yet passed on */
    size_t tail;      /* one past the last byte */
    size_t cap;
} uart_bridge_buf_t;

#define UART_BRIDGE_BATCH 64u   /* [bytes] pass output on at least in chunks this small */

typedef struct {
    avr_t *avr;
    avr_cycle_count_t due;      /* serve the pty when avr->cycle reaches this */
    avr_cycle_count_t poll_cycles;
    int master;                 /* pty master fd (non-blocking) */
    char slave[128];            /* the pty the host opens, e.g. /dev/pts/4 */
    avr_irq_t *irq_input;       /* the UART's UART_IRQ_INPUT */
    int xon;                    /* the UART's receive FIFO has room */
    int listening;              /* a program has the pty open (at the last service) */
    uart_bridge_buf_t out;      /* AVR -> host, not yet taken by the pty */
    uart_bridge_buf_t in;       /* host -> AVR, not yet fed into the UART */
    /* statistics */
    unsigned long long bytes_out;       /* written to the pty */
    unsigned long long bytes_in;        /* fed into the UART */
    unsigned long long bytes_discarded; /* AVR output while no program had the pty open */
    size_t max_pending;                 /* largest backlog of AVR output [bytes] */
    size_t max_unread;                  /* largest output the host had not read yet [bytes] */
} uart_bridge_t;

/* Open a raw pty and connect it to UART `uart` ('0') of `avr`; look for host
 * input every `poll_s` [s] of simulated time. 0 on success, else -1 with a
 * message in err. */
int uart_bridge_open(uart_bridge_t *b, avr_t *avr, char uart, double poll_s, char *err, int errlen);

/* Non-blocking: pass AVR output to the pty, read host input, feed the UART. */
void uart_bridge_service(uart_bridge_t *b);

/* Bytes of AVR output waiting for the host. */
static inline size_t uart_bridge_pending(const uart_bridge_t *b)
{
    return b->out.tail - b->out.head;
}

/* Bytes the pty holds that the host has not read yet (asked of the pty's host
 * side, opened for a moment: FIONREAD); 0 when no program has the port open.
 * With a pty holding tens of kB, this, not uart_bridge_pending(), tells how far
 * the simulation runs ahead of a host that has stopped reading. */
size_t uart_bridge_unread(uart_bridge_t *b);

/* Block up to timeout_ms [ms] until the pty can take output, has input, or the
 * host closed it (or a signal arrives). */
void uart_bridge_wait(uart_bridge_t *b, int timeout_ms);

/* The AVR was reset: its receiver is off until the firmware enables it. */
void uart_bridge_avr_reset(uart_bridge_t *b);

void uart_bridge_close(uart_bridge_t *b);

#endif
