/*
 * uart_bridge.c - the simulated AVR's UART on a pseudo-terminal, losing no byte
 * (see uart_bridge.h).
 */
#define _GNU_SOURCE
#include "uart_bridge.h"

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

#include <avr_uart.h>

#define IN_MAX (64u * 1024u)   /* host input held for the UART at most [bytes]; the rest waits in the kernel */
#define READ_CHUNK 4096u

static void buf_compact(uart_bridge_buf_t *q)
{
    if (q->head == 0)
        return;
    memmove(q->data, q->data + q->head, q->tail - q->head);
    q->tail -= q->head;
    q->head = 0;
}

/* Room for at least n more bytes at q->tail (grows the buffer; exits if out of memory). */
static void buf_reserve(uart_bridge_buf_t *q, size_t n)
{
    if (q->cap - q->tail >= n)
        return;
    buf_compact(q);
    if (q->cap - q->tail >= n)
        return;
    {
        size_t cap = q->cap ? q->cap : 4096u;
        uint8_t *d;
        while (cap - q->tail < n)
            cap *= 2;
        d = realloc(q->data, cap);
        if (!d) {
            fprintf(stderr, "labkit-hil: error: out of memory for the UART buffer (%zu bytes)\n", cap);
            exit(2);
        }
        q->data = d;
        q->cap = cap;
    }
}

/* ---- UART irqs ------------------------------------------------------------------ */

/* The firmware wrote a byte to UDR0. */
static void on_uart_output(struct avr_irq_t *irq, uint32_t value, void *param)
{
    uart_bridge_t *b = param;
    size_t pending;
    (void)irq;
    buf_reserve(&b->out, 1);
    b->out.data[b->out.tail++] = (uint8_t)value;
    pending = uart_bridge_pending(b);
    if (pending > b->max_pending)
        b->max_pending = pending;
    if (value == '\n' || pending >= UART_BRIDGE_BATCH)
        b->due = b->avr->cycle;                       /* a line is complete: pass it on now */
    else if (pending == 1 && b->due > b->avr->cycle + b->poll_cycles)
        b->due = b->avr->cycle + b->poll_cycles;      /* the start of a line: at the latest after one poll */
}

/* The UART's receive FIFO is empty (raised while the firmware reads it). */
static void on_uart_xon(struct avr_irq_t *irq, uint32_t value, void *param)
{
    uart_bridge_t *b = param;
    (void)irq;
    (void)value;
    b->xon = 1;
    if (b->in.head < b->in.tail)
        b->due = b->avr->cycle;   /* feed the rest of the host's input (from the run loop, not from here) */
}

/* value 1: the receive FIFO is full, or the receiver was disabled. */
static void on_uart_xoff(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    if (value)
        ((uart_bridge_t *)param)->xon = 0;
}

/* ---- set-up ------------------------------------------------------------------------ */

int uart_bridge_open(uart_bridge_t *b, avr_t *avr, char uart, double poll_s, char *err, int errlen)
{
    struct termios tio;
    uint32_t flags = 0;
    avr_irq_t *out, *xon, *xoff;
    const char *name;
    int slave;

    memset(b, 0, sizeof *b);
    b->avr = avr;
    b->poll_cycles = (avr_cycle_count_t)(poll_s * (double)avr->frequency);
    if (b->poll_cycles < 1)
        b->poll_cycles = 1;
    b->due = 0;
    b->master = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (b->master < 0 || grantpt(b->master) != 0 || unlockpt(b->master) != 0 ||
        !(name = ptsname(b->master)) || strlen(name) >= sizeof b->slave) {
        snprintf(err, (size_t)errlen, "cannot open a pseudo-terminal: %s", strerror(errno));
        return -1;
    }
    strcpy(b->slave, name);
    /* raw: bytes pass unchanged, no echo (the host sets its own modes when it opens the port) */
    if (tcgetattr(b->master, &tio) == 0) {
        cfmakeraw(&tio);
        tcsetattr(b->master, TCSANOW, &tio);
    }
    /* Open and close the slave once: from now on the master reports a hang-up
     * (POLLHUP) whenever no program has the port open, also before the first. */
    slave = open(b->slave, O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (slave < 0) {
        snprintf(err, (size_t)errlen, "cannot open the pseudo-terminal %s: %s", b->slave, strerror(errno));
        return -1;
    }
    close(slave);

    /* the UART's own console dump would print the firmware's lines on stderr */
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS(uart), &flags);
    flags &= ~(uint32_t)AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS(uart), &flags);

    b->irq_input = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(uart), UART_IRQ_INPUT);
    out = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(uart), UART_IRQ_OUTPUT);
    xon = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(uart), UART_IRQ_OUT_XON);
    xoff = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(uart), UART_IRQ_OUT_XOFF);
    if (!b->irq_input || !out || !xon || !xoff) {
        snprintf(err, (size_t)errlen, "simavr has no UART%c irqs", uart);
        return -1;
    }
    avr_irq_register_notify(out, on_uart_output, b);
    avr_irq_register_notify(xon, on_uart_xon, b);
    avr_irq_register_notify(xoff, on_uart_xoff, b);
    b->xon = 0;           /* the receiver is off until the firmware's Serial.begin() */
    b->listening = 0;
    return 0;
}

void uart_bridge_avr_reset(uart_bridge_t *b)
{
    b->xon = 0;           /* a reset clears RXEN0; the UART raises XON once it is enabled again */
}

void uart_bridge_close(uart_bridge_t *b)
{
    if (b->master >= 0)
        close(b->master);
    b->master = -1;
    free(b->out.data);
    free(b->in.data);
    memset(&b->out, 0, sizeof b->out);
    memset(&b->in, 0, sizeof b->in);
}

/* ---- the run-loop side ---------------------------------------------------------------- */

static void feed_uart(uart_bridge_t *b)
{
    /* each byte may make the FIFO full: the UART then raises XOFF at once (on_uart_xoff) */
    while (b->xon && b->in.head < b->in.tail) {
        avr_raise_irq(b->irq_input, b->in.data[b->in.head++]);
        b->bytes_in++;
    }
    if (b->in.head == b->in.tail)
        b->in.head = b->in.tail = 0;
}

static void write_output(uart_bridge_t *b)
{
    while (b->out.head < b->out.tail) {
        ssize_t n = write(b->master, b->out.data + b->out.head, b->out.tail - b->out.head);
        if (n > 0) {
            b->out.head += (size_t)n;
            b->bytes_out += (unsigned long long)n;
        } else if (n < 0 && errno == EINTR) {
            continue;
        } else {
            break;        /* EAGAIN: the pty is full; the rest stays pending */
        }
    }
    if (b->out.head == b->out.tail)
        b->out.head = b->out.tail = 0;
}

static void read_input(uart_bridge_t *b)
{
    for (;;) {
        ssize_t n;
        if (b->in.tail - b->in.head >= IN_MAX)
            return;       /* the firmware is not reading: leave the rest to the kernel (host's write waits) */
        buf_reserve(&b->in, READ_CHUNK);
        n = read(b->master, b->in.data + b->in.tail, READ_CHUNK);
        if (n > 0) {
            b->in.tail += (size_t)n;
            if ((size_t)n < READ_CHUNK)
                return;
        } else if (n < 0 && errno == EINTR) {
            continue;
        } else {
            return;       /* EAGAIN: nothing more; EIO: the host closed the port */
        }
    }
}

void uart_bridge_service(uart_bridge_t *b)
{
    struct pollfd p;
    p.fd = b->master;
    p.events = POLLIN | (uart_bridge_pending(b) ? POLLOUT : 0);
    p.revents = 0;
    if (poll(&p, 1, 0) < 0)
        p.revents = 0;    /* EINTR: try again at the next service */
    if (p.revents & POLLIN)
        read_input(b);    /* also what the host wrote just before it closed the port */
    b->listening = !(p.revents & POLLHUP);
    if (!b->listening) {
        /* nobody has the port open: nothing can receive this (a real board's
         * USB-serial chip drops it too); the board keeps running */
        b->bytes_discarded += uart_bridge_pending(b);
        b->out.head = b->out.tail = 0;
    } else if (p.revents & POLLOUT) {
        write_output(b);
    }
    feed_uart(b);
    b->due = b->avr->cycle + b->poll_cycles;
}

size_t uart_bridge_unread(uart_bridge_t *b)
{
    int fd, n = 0;
    if (!b->listening)
        return 0;
    /* a second, momentary opening of the host's side: the host keeps it open, so closing
     * ours is no hang-up; O_NONBLOCK, O_NOCTTY: it neither waits nor becomes our terminal */
    fd = open(b->slave, O_RDONLY | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0)
        return 0;
    if (ioctl(fd, FIONREAD, &n) != 0 || n < 0)
        n = 0;
    close(fd);
    if ((size_t)n > b->max_unread)
        b->max_unread = (size_t)n;
    return (size_t)n;
}

void uart_bridge_wait(uart_bridge_t *b, int timeout_ms)
{
    struct pollfd p;
    p.fd = b->master;
    /* input only while there is room for it, else a firmware that does not read would make this spin */
    p.events = POLLOUT | (b->in.tail - b->in.head < IN_MAX ? POLLIN : 0);
    p.revents = 0;
    poll(&p, 1, timeout_ms);   /* returns at once on POLLHUP; EINTR (a signal) is fine too */
}
