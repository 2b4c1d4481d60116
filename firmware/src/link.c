#include "link.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <string.h>
#include <util/atomic.h>

#define CTS_HELD() ((PIND & _BV(LINK_CTS_BIT)) != 0)

/*
 * Single producer (main loop: head) and single consumer (UDRE interrupt: tail), free-running
 * 8-bit indices: each side writes only its own index, so neither needs to lock the other out.
 */
static uint8_t ring[RING_FRAMES][FRAME_BYTES];
static volatile uint8_t ring_head;
static volatile uint8_t ring_tail;
/* The frame at ring_tail while it is being sent (interrupt only): its slot stays taken. */
static const uint8_t *tx_next;
static const uint8_t *tx_end;
static volatile uint32_t frames_sent;

/* The free-running 8-bit indices need a power of two up to 128 (C99 has no _Static_assert). */
typedef char ring_frames_is_a_power_of_two_up_to_128
    [((RING_FRAMES & (RING_FRAMES - 1U)) == 0U && RING_FRAMES <= 128U) ? 1 : -1];

void link_init(void)
{
    DDRD &= (uint8_t)~_BV(LINK_CTS_BIT);
    PORTD &= (uint8_t)~_BV(LINK_CTS_BIT); /* no pull-up: the board's pull-down means clear */

    UBRR1H = (uint8_t)(LINK_UBRR >> 8);
    UBRR1L = (uint8_t)LINK_UBRR;
    UCSR1A = 0;
    UCSR1C = _BV(UCSZ11) | _BV(UCSZ10); /* 8N1 */
    UCSR1B = _BV(TXEN1);
}

void link_write_text(const char *text)
{
    while (*text != '\0') {
        while (CTS_HELD() || (UCSR1A & _BV(UDRE1)) == 0) {
        }
        UDR1 = (uint8_t)*text++;
    }
}

bool link_queue_frame(const uint8_t frame[FRAME_BYTES])
{
    uint8_t head = ring_head;
    if ((uint8_t)(head - ring_tail) >= RING_FRAMES) {
        return false;
    }
    memcpy(ring[head & (RING_FRAMES - 1U)], frame, FRAME_BYTES);
    /* The frame's bytes must be in RAM before the interrupt can see the new head. */
    __asm__ __volatile__("" ::: "memory");
    ring_head = (uint8_t)(head + 1U);
    return true;
}

void link_poll(void)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        if (!CTS_HELD() && ring_head != ring_tail) {
            UCSR1B |= _BV(UDRIE1);
        }
    }
}

uint32_t link_frames_sent(void)
{
    uint32_t sent;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        sent = frames_sent;
    }
    return sent;
}

ISR(USART1_UDRE_vect)
{
    /* CTS is checked before every byte: a held link delays a frame, it never cuts one. */
    if (CTS_HELD()) {
        UCSR1B &= (uint8_t)~_BV(UDRIE1);
        return;
    }
    if (tx_next == NULL) {
        uint8_t tail = ring_tail;
        if (tail == ring_head) {
            UCSR1B &= (uint8_t)~_BV(UDRIE1);
            return;
        }
        tx_next = ring[tail & (RING_FRAMES - 1U)];
        tx_end = tx_next + FRAME_BYTES;
    }
    UDR1 = *tx_next++;
    if (tx_next == tx_end) {
        tx_next = NULL;
        ring_tail = (uint8_t)(ring_tail + 1U);
        frames_sent++;
    }
}
