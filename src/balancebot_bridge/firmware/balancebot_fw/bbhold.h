/*
 * bbhold: arming, on-board hold mode and motor timeouts, one step per sample tick (portable C99,
 * AVR and host gcc). Python twin: balancebot_bridge/hold.py (same rules, see its docstring);
 * both are checked against firmware/test/hold_vectors.txt.
 */
#ifndef BBHOLD_H
#define BBHOLD_H

#include <stdint.h>

#include "bbproto.h"

#ifdef __cplusplus
extern "C" {
#endif

enum bb_mode {
  BB_MODE_DISARMED = 0,
  BB_MODE_IDLE = 1,
  BB_MODE_HOST = 2,
  BB_MODE_HOLD = 3,
  BB_MODE_HANDBACK = 4,
  BB_MODE_TILT = 5
};

typedef struct {
  uint8_t armed;
  uint8_t tilt_fault;
  uint8_t have_cmd;      /* a valid PWM frame arrived since arming */
  uint32_t cmd_age_ms;   /* ms since the newest one */
  int16_t cmd_pwm[2];
  float tilt_rad;
  float rate_radps;
  float wheel_cps;       /* mean encoder rate of both wheels, counts/s */
  uint16_t watchdog_ms;  /* CONFIG watchdog (used when hold is off) */
} bb_hold_in_t;

typedef struct {
  uint8_t mode;
  uint16_t entries;
  uint16_t handbacks;
  uint16_t timeouts;
  int16_t hold_pwm[2];
  uint8_t blend;
} bb_hold_state_t;

void bb_hold_init(bb_hold_state_t *s);

/* Signed duty (saturated at +-1) -> signed PWM with the dead zone added back (0 stays 0). */
int16_t bb_duty_to_pwm(float duty, uint8_t dead_zone);

/* One tick: updates *s, writes the PWM pair for the motors into out. */
void bb_hold_step(const bb_hold_config_t *c, bb_hold_state_t *s, const bb_hold_in_t *in,
                  int16_t out[2]);

#ifdef __cplusplus
}
#endif

#endif /* BBHOLD_H */
