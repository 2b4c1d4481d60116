/*
 * The serial link: a ring of whole frames between the sampler and USART1.
 *
 * The main loop queues frames; the UART's data-register-empty interrupt sends them byte
 * by byte while CTS is clear. A link slower than the sampling fills the ring, and then
 * whole new frames are dropped (and counted) instead of samples or parts of frames.
 */
#ifndef CAREWATCH_LINK_H
#define CAREWATCH_LINK_H

#include <stdbool.h>
#include <stdint.h>

#include "board.h"

void link_init(void);

/* Sends text by polling (start-up only, before the ring is in use). */
void link_write_text(const char *text);

/* Copies a frame into the ring; false (the frame dropped) when the ring is full. */
bool link_queue_frame(const uint8_t frame[FRAME_BYTES]);

/* Starts sending what the ring holds, unless CTS is held (called once per sample instant). */
void link_poll(void);

/* Frames whose last byte went to the UART since start. */
uint32_t link_frames_sent(void);

#endif
