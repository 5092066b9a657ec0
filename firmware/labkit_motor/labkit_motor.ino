/*
 * labkit_motor.ino - EMG30 lab firmware for an Arduino Uno (ATmega328P, 16 MHz).
 *
 * Serial protocol v1 (firmware/PROTOCOL.md) at 115200 8N1: open-loop voltage
 * or on-board PI speed control at a host-chosen period, one sample line per
 * period, a watchdog that puts the motor at 0 V when the host goes silent, and
 * driver-fault latching.
 *
 * Hardware (default): Pololu Dual MC33926 Motor Driver Shield, motor 1
 *   nD2 = 4 (outputs disabled when low), M1DIR = 7, M1PWM = 9 (timer1, 20 kHz),
 *   nSF = 12 (status flag, low = fault), M1FB = A0 (current sense, 525 mV/A);
 *   EMG30 encoder A/B on pins 2/3 (INT0/INT1), 4x decoding, 360 counts/rev.
 * Build with -DLK_DRIVER_L6207=1 (or edit below) for an L6207 bridge:
 *   IN1 = 9 (PWM), IN2 = 7 (direction), ENA = 4 (open-drain: the L6207 pulls
 *   it low on a fault; the firmware drives it low to disable), SENSE -> A0.
 *
 * Everything that decides what the motor does (parser, PI, watchdog, faults,
 * sample lines) is portable C in src/ and unit-tested on the host; this file
 * only connects it to the pins and timers.
 *
 * Timing: timer2 interrupts at exactly 1 kHz (the control tick); encoder edges
 * interrupt on both channels; loop() reads the serial port, handles command
 * lines and prints the lines the tick queued. If the host link cannot keep up
 * (a very short TS), sample lines are dropped, never the control tick delayed:
 * the host sees the gap in the sequence numbers.
 */
#include <avr/sleep.h>
#include <avr/wdt.h>

#include "src/lk_dev.h"
#include "src/lk_line.h"

/* ---- build options ------------------------------------------------------ */
#ifndef LK_DRIVER_L6207
#define LK_DRIVER_L6207 0     /* 1: L6207 bridge instead of the MC33926 shield */
#endif
#ifndef LK_VSUP_MV
#define LK_VSUP_MV 12000      /* motor supply [mV]: the EMG30's rated 12 V */
#endif
#ifndef LK_MOTOR_INVERT
#define LK_MOTOR_INVERT 0     /* 1: swap the motor's sense (wires reversed) */
#endif
#ifndef LK_ENCODER_INVERT
#define LK_ENCODER_INVERT 0   /* 1: swap the encoder's sense (A/B reversed) */
#endif
#ifndef LK_ISENSE_MV_PER_A
#if LK_DRIVER_L6207
#define LK_ISENSE_MV_PER_A 0  /* L6207: sense resistor [mOhm] = mV/A; 0 = not wired */
#else
#define LK_ISENSE_MV_PER_A 525 /* MC33926 FB: 525 mV/A (Pololu shield) */
#endif
#endif

/* ---- pins ----------------------------------------------------------------- */
static const uint8_t PIN_ENC_A = 2;   /* PD2 / INT0 */
static const uint8_t PIN_ENC_B = 3;   /* PD3 / INT1 */
static const uint8_t PIN_ENABLE = 4;  /* MC33926 nD2, L6207 ENA */
static const uint8_t PIN_DIR = 7;     /* MC33926 M1DIR, L6207 IN2 */
static const uint8_t PIN_PWM = 9;     /* OC1A: MC33926 M1PWM, L6207 IN1 */
static const uint8_t PIN_NSF = 12;    /* MC33926 nSF */

/* Timer1, mode 8 (phase and frequency correct, TOP = ICR1), no prescaler:
 * f_pwm = 16 MHz / (2 * 400) = 20 kHz; duty = OCR1A / 400. */
#define PWM_TOP 400

/* ---- encoder: 4x quadrature decoding ---------------------------------------
 * State s = A | B << 1. Positive direction: 0 -> 1 -> 3 -> 2 -> 0 (A leads B).
 * QDEC[old << 2 | new]: +1, -1, 0 (no change) or 0 with an error count
 * (both channels changed: an edge was missed). At the EMG30's top speed
 * (~22 rad/s = ~1260 counts/s) edges are ~0.8 ms apart; each ISR takes ~3 us. */
static const int8_t QDEC[16] = {0, +1, -1, 0, -1, 0, 0, +1, +1, 0, 0, -1, 0, -1, +1, 0};
static const uint8_t QBAD[16] = {0, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 0};
static volatile uint32_t enc_count;   /* raw count, wraps */
static volatile uint16_t enc_errors;  /* missed edges (diagnostic) */
static uint8_t enc_state;

ISR(INT0_vect)
{
    uint8_t s = (uint8_t)((PIND >> 2) & 3u);   /* A = PD2, B = PD3 */
    uint8_t k = (uint8_t)((enc_state << 2) | s);
    enc_state = s;
    if (QBAD[k]) {
        enc_errors++;
        return;
    }
#if LK_ENCODER_INVERT
    enc_count -= (uint32_t)(int32_t)QDEC[k];
#else
    enc_count += (uint32_t)(int32_t)QDEC[k];
#endif
}
ISR(INT1_vect, ISR_ALIASOF(INT0_vect));

/* ---- the device and the lines the tick queues -------------------------- */
static lk_dev_t dev;
static lk_line_t rx;

struct event_t {
    uint8_t kind;         /* 'D' sample, 'F' fault */
    lk_sample_t s;        /* sample, or s.fault for 'F' */
};
#define RING_SIZE 8
static event_t ring[RING_SIZE];
static volatile uint8_t ring_head, ring_tail;   /* ISR writes head, loop() tail */
static uint8_t pending_fault;                   /* F line waiting for ring space */
static volatile uint16_t dropped_samples;       /* diagnostic */

static bool ring_push(uint8_t kind, const lk_sample_t *s)
{
    uint8_t next = (uint8_t)((ring_head + 1) % RING_SIZE);
    if (next == ring_tail)
        return false;
    ring[ring_head].kind = kind;
    ring[ring_head].s = *s;
    ring_head = next;
    return true;
}

/* ---- drive ----------------------------------------------------------------- */
static int16_t applied_pwm = 0x7fff;  /* forces the first write */
static uint8_t applied_disable = 0xff;

static void drive(int16_t pwm, uint8_t disable)
{
    if (pwm != applied_pwm) {
        bool rev = pwm < 0;
        uint16_t mag = (uint16_t)(rev ? -pwm : pwm);
        if (LK_MOTOR_INVERT)
            rev = !rev;
#if LK_DRIVER_L6207
        /* IN2 high reverses; IN1 = IN2 brakes, so the duty is inverted */
        OCR1A = rev ? (uint16_t)(PWM_TOP - mag) : mag;
#else
        OCR1A = mag;
#endif
        digitalWrite(PIN_DIR, rev ? HIGH : LOW);
        applied_pwm = pwm;
    }
    if (disable != applied_disable) {
#if LK_DRIVER_L6207
        /* ENA is open drain: release it (external pull-up) or pull it low */
        if (disable) {
            digitalWrite(PIN_ENABLE, LOW);
            pinMode(PIN_ENABLE, OUTPUT);
        } else {
            pinMode(PIN_ENABLE, INPUT);
        }
#else
        /* MC33926: toggling nD2 also resets its fault latch */
        digitalWrite(PIN_ENABLE, disable ? LOW : HIGH);
#endif
        applied_disable = disable;
    }
}

static uint8_t driver_fault_low(void)
{
#if LK_DRIVER_L6207
    return applied_disable ? 0 : (digitalRead(PIN_ENABLE) == LOW);
#else
    return digitalRead(PIN_NSF) == LOW;
#endif
}

/* ---- the 1 kHz control tick (timer2 compare A) ---------------------------- */
ISR(TIMER2_COMPA_vect)
{
    static int32_t i_abs_mA;
    lk_sample_t s;
    uint8_t flags;

    /* current sense: read the conversion started on the previous tick (~104 us),
     * start the next. V = ADC * 5 V / 1024 = ADC * 78125/16 uV; i [mA] = V [uV] / (mV per A). */
    if (!(ADCSRA & _BV(ADSC))) {
        uint16_t adc = ADC;
        if (LK_ISENSE_MV_PER_A > 0)
            i_abs_mA = (int32_t)(((uint32_t)adc * 78125UL / 16UL + LK_ISENSE_MV_PER_A / 2) /
                                 (LK_ISENSE_MV_PER_A > 0 ? LK_ISENSE_MV_PER_A : 1));
        ADCSRA |= _BV(ADSC);
    }

    flags = lk_dev_tick(&dev, enc_count, i_abs_mA, driver_fault_low(), &s);
    drive(lk_dev_pwm(&dev), dev.fault == LK_FAULT_DRIVER);

    if (flags & LK_TICK_FAULT)
        pending_fault = dev.fault;
    if (pending_fault) {
        lk_sample_t f = {0, 0, 0, 0, 0, 0, 0};
        f.fault = pending_fault;
        if (ring_push('F', &f))
            pending_fault = 0;
    }
    if ((flags & LK_TICK_SAMPLE) && !ring_push('D', &s))
        dropped_samples++;
}

/* ---- setup and loop --------------------------------------------------------- */

/* The AVR watchdog stays enabled across a watchdog reset: switch it off before
 * the Arduino start-up code runs (avr-libc FAQ, <avr/wdt.h>). */
void lk_wdt_init(void) __attribute__((naked, used, section(".init3")));
void lk_wdt_init(void)
{
    MCUSR = 0;
    wdt_disable();
}

static void send_line(const char *s)
{
    Serial.write(s);
    Serial.write('\n');
}

#if LK_DRIVER_L6207
static const char DRIVER_NAME[] PROGMEM = "L6207";
#else
static const char DRIVER_NAME[] PROGMEM = "MC33926";
#endif

void setup()
{
    lk_config_t cfg;
    char line[LK_REPLY_MAX];

    cfg.vsup_mV = LK_VSUP_MV;
    cfg.pwm_top = PWM_TOP;
    cfg.cpr = 360;              /* EMG30: 360 counts per output revolution (4x) */
    cfg.driver = DRIVER_NAME;

    lk_dev_init(&dev, &cfg);
    lk_line_init(&rx);

    /* drive pins: 0 V, outputs enabled */
    pinMode(PIN_DIR, OUTPUT);
    digitalWrite(PIN_DIR, LOW);
    pinMode(PIN_PWM, OUTPUT);
#if LK_DRIVER_L6207
    pinMode(PIN_ENABLE, INPUT);
#else
    pinMode(PIN_ENABLE, OUTPUT);
    digitalWrite(PIN_ENABLE, HIGH);
    pinMode(PIN_NSF, INPUT_PULLUP);
#endif
    /* timer1: 20 kHz PWM on OC1A (pin 9), mode 8, clk/1 */
    TCCR1A = _BV(COM1A1);
    TCCR1B = _BV(WGM13) | _BV(CS10);
    ICR1 = PWM_TOP;
    OCR1A = 0;
    drive(0, 0);

    /* encoder: both channels, interrupt on any change (ISCx0) */
    pinMode(PIN_ENC_A, INPUT_PULLUP);
    pinMode(PIN_ENC_B, INPUT_PULLUP);
    enc_state = (uint8_t)((PIND >> 2) & 3u);
    EICRA = _BV(ISC00) | _BV(ISC10);
    EIFR = _BV(INTF0) | _BV(INTF1);
    EIMSK = _BV(INT0) | _BV(INT1);

    /* ADC: channel 0 (A0), AVcc reference, clk/128 (125 kHz, 104 us per conversion) */
    ADMUX = _BV(REFS0);
    ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
    ADCSRA |= _BV(ADSC);

    Serial.begin(115200);
    /* an empty line first: if a reset cut a line short, the banner still starts
     * a line of its own */
    Serial.write('\n');
    lk_format_banner(line, sizeof line);
    send_line(line);

    /* timer2: CTC, clk/64 = 250 kHz, OCR2A = 249 -> exactly 1 kHz */
    TCCR2A = _BV(WGM21);
    TCCR2B = _BV(CS22);
    OCR2A = 249;
    TCNT2 = 0;
    TIMSK2 = _BV(OCIE2A);

    /* AVR watchdog: resets the board if loop() ever stalls for 0.5 s */
    wdt_enable(WDTO_500MS);
}

void loop()
{
    char out[LK_REPLY_MAX];

    wdt_reset();

    /* command lines: parse without a lock, apply atomically */
    while (Serial.available() > 0) {
        uint8_t r = lk_line_feed(&rx, (uint8_t)Serial.read());
        if (r == LK_LINE_READY) {
            lk_cmd_t cmd;
            uint8_t n;
            lk_parse(rx.buf, rx.line_len, &cmd);
            noInterrupts();
            n = lk_dev_apply(&dev, &cmd, out, sizeof out);
            interrupts();
            if (n)
                send_line(out);
        } else if (r == LK_LINE_TOOLONG) {
            lk_dev_toolong(&dev, out, sizeof out);
            send_line(out);
        }
    }

    /* lines queued by the tick, oldest first. A sample line waits in the ring
     * until the transmit buffer has room for all of it (loop() never blocks on
     * a sample); only when the ring is full does the tick drop one (seq gap). */
    bool waiting = false;
    while (ring_tail != ring_head) {
        event_t ev;
        noInterrupts();
        ev = ring[ring_tail];
        interrupts();
        if (ev.kind == 'F') {
            lk_format_fault(ev.s.fault, out, sizeof out);
        } else {
            lk_format_sample(&ev.s, out, sizeof out);
            if (Serial.availableForWrite() <= (int)strlen(out)) {
                waiting = true;        /* the UART's next interrupt wakes us */
                break;
            }
        }
        send_line(out);
        noInterrupts();
        ring_tail = (uint8_t)((ring_tail + 1) % RING_SIZE);
        interrupts();
    }

    /* Nothing to do: idle until the next interrupt (serial byte, encoder edge,
     * the 1 kHz tick at the latest). Checking and sleeping with interrupts off,
     * then "sei; sleep", cannot miss a wake-up: the instruction after sei runs
     * before any interrupt. (It also lets the simulator skip idle time.) */
    set_sleep_mode(SLEEP_MODE_IDLE);
    noInterrupts();
    if (Serial.available() == 0 && (ring_tail == ring_head || waiting)) {
        sleep_enable();
        interrupts();
        sleep_cpu();
        sleep_disable();
    }
    interrupts();
}
