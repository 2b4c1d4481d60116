/*
 * The CareWatch board: clock, rates, pins and the frame layout of docs/protocol.md.
 *
 * This header is shared by the firmware (avr-gcc) and the simavr harness (host gcc),
 * so the harness measures against the same constants the firmware is built with.
 */
#ifndef CAREWATCH_BOARD_H
#define CAREWATCH_BOARD_H

#include <stdint.h>

#define FIRMWARE_VERSION "1.0.0"

/* 7.3728 MHz = 64 * 115200: every standard baud rate divides it exactly. */
#define BOARD_F_CPU_HZ 7372800UL
#define LINK_BAUD 115200UL
#define LINK_UBRR ((BOARD_F_CPU_HZ / (16UL * LINK_BAUD)) - 1U) /* 3, 0.0 % baud error */

/*
 * 162 Hz from Timer1 in CTC mode at clk/1: 7372800 / 162 = 45511.1 cycles, so the period
 * is 45511 cycles, 162.0004 Hz (+2.4 ppm, ten times below a crystal's tolerance).
 */
#define SAMPLE_HZ 162U
#define SAMPLE_PERIOD_CYCLES 45511U

/* ADC clock F_CPU / 64 = 115.2 kHz, inside the 50..200 kHz band for full 10-bit accuracy. */
#define ADC_PRESCALER_BITS 6U /* ADPS2:0 = 110 */

/*
 * Each conversion sequence starts this many cycles (35 us) after its compare match, later
 * than the longest stretch with interrupts held off, so the start does not vary with it.
 */
#define ADC_START_PHASE_CYCLES 256U
#define ADC_REFERENCE_MV 3300U /* AVCC, the accelerometers' own supply (ratiometric) */

#define N_SENSORS 2U
#define N_CHANNELS (3U * N_SENSORS)

/* ADC multiplexer input of each channel, in the protocol's order a1x a1y a1z a2x a2y a2z. */
#define CHANNEL_MUX_INPUTS {0U, 1U, 2U, 3U, 4U, 5U}

/*
 * The link is USART1 (PD3 TXD1, PD2 RXD1): USART0's pins PE0/PE1 double as the ISP
 * programming lines of the ATmega128. PD4 is the link's CTS input, active low (TTL
 * level, as on a radio module or a MAX3232's output); a pull-down on the board keeps an
 * unconnected CTS "clear to send".
 */
#define LINK_CTS_PORT_LETTER 'D'
#define LINK_CTS_BIT 4U

/* Radio frame (docs/protocol.md, section 1). */
#define FRAME_SYNC0 0xA5U
#define FRAME_SYNC1 0x5AU
#define FRAME_HEADER_BYTES 10U
#define FRAME_PAYLOAD_BYTES (N_SENSORS == 2U ? 8U : 4U)
#define FRAME_BYTES (FRAME_HEADER_BYTES + FRAME_PAYLOAD_BYTES + 2U)

/* Frames the ring holds while the link is slower than the sampling (0.4 s at 162 Hz). */
#define RING_FRAMES 64U

#define DEFAULT_RADIO_ID 0xB0A1UL

/*
 * Counters the firmware keeps in RAM (the harness reads them by the symbol name
 * board_stats). Only uint32_t fields, so the layout is the same on the AVR and the host.
 */
typedef struct board_stats {
    uint32_t samples;        /* sample instants completed (six conversions each) */
    uint32_t frames_queued;  /* frames put into the ring */
    uint32_t frames_dropped; /* frames not queued because the ring was full */
    uint32_t frames_sent;    /* frames whose last byte went to the UART */
    uint32_t overruns;       /* sample instants whose frame was not built in time */
    uint32_t late_starts;    /* sequences started after ADC_START_PHASE_CYCLES */
} board_stats_t;

#endif
