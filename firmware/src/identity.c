#include "identity.h"

#include <avr/eeprom.h>

#include "board.h"

/*
 * The .eeprom section becomes build/carewatch-board.eep: flash it once per board with the
 * board's own id (make RADIO_ID=...). The EESAVE fuse keeps it across firmware updates.
 */
#ifndef RADIO_ID
#define RADIO_ID DEFAULT_RADIO_ID
#endif

identity_t EEMEM board_identity = {.radio_id = RADIO_ID, .boot = 0};

identity_t identity_power_up(void)
{
    identity_t id;
    eeprom_read_block(&id, &board_identity, sizeof id);
    if (id.radio_id == 0xFFFFFFFFUL) { /* an erased EEPROM: the build's default id */
        id.radio_id = RADIO_ID;
        eeprom_update_dword(&board_identity.radio_id, id.radio_id);
    }
    id.boot++;
    /* One write per power-up: 100,000 cycles of endurance are centuries of daily restarts. */
    eeprom_update_byte(&board_identity.boot, id.boot);
    return id;
}
