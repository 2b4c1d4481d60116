#include "sampler.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

static const uint8_t mux_inputs[N_CHANNELS] = CHANNEL_MUX_INPUTS;

/* Written by the ADC interrupt only. */
static uint16_t converting[N_CHANNELS];
static uint8_t next_channel;
static uint16_t instants;

/* Written by the interrupts, read by sampler_take with interrupts disabled. */
volatile bool sampler_sample_waiting;
static sample_t completed;
static uint16_t late_starts;

/* ADMUX: AVCC reference (REFS1:0 = 01), right-adjusted result. */
#define ADMUX_FOR(input) ((uint8_t)(_BV(REFS0) | (input)))
#define ADCSRA_CONVERT ((uint8_t)(_BV(ADEN) | _BV(ADSC) | _BV(ADIE) | ADC_PRESCALER_BITS))

void sampler_start(void)
{
    ADCSRA = 0; /* off between sequences: see the compare interrupt */
    TCCR1A = 0;
    TCNT1 = 0;
    OCR1A = SAMPLE_PERIOD_CYCLES - 1U;
    TIFR = _BV(OCF1A);
    TIMSK |= _BV(OCIE1A);
    TCCR1B = _BV(WGM12) | _BV(CS10); /* CTC on OCR1A at clk/1 */
}

ISR(TIMER1_COMPA_vect)
{
    /*
     * The ATmega128's ADC cannot be triggered by a timer, so this interrupt starts the
     * sequence. Its entry latency varies with whatever held interrupts off when the match
     * came (a UART byte, at most ~120 cycles); waiting for a fixed Timer1 count removes that
     * variation, so every sequence starts the same number of cycles after its compare match.
     * Enabling the ADC here, not earlier, restarts its prescaler too, so the conversion also
     * begins at the same phase of the ADC clock (in a running prescaler it would wander by
     * up to 64 cycles from sample to sample).
     */
    if (TCNT1 >= ADC_START_PHASE_CYCLES) {
        late_starts++;
    }
    while (TCNT1 < ADC_START_PHASE_CYCLES) {
    }
    ADMUX = ADMUX_FOR(mux_inputs[0]);
    ADCSRA = ADCSRA_CONVERT;
    next_channel = 0;
}

ISR(ADC_vect)
{
    converting[next_channel] = ADC;
    next_channel++;
    if (next_channel < N_CHANNELS) {
        ADMUX = ADMUX_FOR(mux_inputs[next_channel]);
        ADCSRA = ADCSRA_CONVERT;
        return;
    }
    ADCSRA = 0; /* the datasheet's advice before sleeping: the ADC draws current when enabled */
    for (uint8_t k = 0; k < N_CHANNELS; k++) {
        completed.counts[k] = converting[k];
    }
    completed.seq = instants++;
    completed.late_starts = late_starts;
    sampler_sample_waiting = true;
}

bool sampler_take(sample_t *out)
{
    bool taken = false;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        if (sampler_sample_waiting) {
            *out = completed;
            sampler_sample_waiting = false;
            taken = true;
        }
    }
    return taken;
}
