/* The board's identity in EEPROM: its radio id and a boot counter. */
#ifndef CAREWATCH_IDENTITY_H
#define CAREWATCH_IDENTITY_H

#include <stdint.h>

typedef struct identity {
    uint32_t radio_id;
    uint8_t boot;
} identity_t;

/* Reads the identity and counts this power-up: the returned boot is the stored one + 1. */
identity_t identity_power_up(void);

#endif
