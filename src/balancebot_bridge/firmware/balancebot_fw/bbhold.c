/* bbhold: see bbhold.h and balancebot_bridge/hold.py (the rules are documented there). */
#include "bbhold.h"

#include <string.h>

void bb_hold_init(bb_hold_state_t *s) {
  memset(s, 0, sizeof *s);
  s->mode = BB_MODE_DISARMED;
}

int16_t bb_duty_to_pwm(float duty, uint8_t dead_zone) {
  float mag;
  int16_t pwm;
  if (!(duty == duty) || duty == 0.0f) { /* NaN or zero */
    return 0;
  }
  mag = duty < 0.0f ? -duty : duty;
  if (mag > 1.0f) {
    mag = 1.0f;
  }
  pwm = (int16_t)((float)dead_zone + mag * (float)(BB_PWM_MAX - dead_zone) + 0.5f);
  if (pwm > BB_PWM_MAX) {
    pwm = BB_PWM_MAX;
  }
  return duty > 0.0f ? pwm : (int16_t)-pwm;
}

static int16_t tdiv(int32_t a, int32_t b) {
  return (int16_t)(a / b); /* C99: truncates toward zero */
}

void bb_hold_step(const bb_hold_config_t *c, bb_hold_state_t *s, const bb_hold_in_t *in,
                  int16_t out[2]) {
  uint8_t prev = s->mode;
  uint8_t enabled = (uint8_t)(c->after_ms > 0);
  uint32_t timeout = enabled ? c->timeout_ms : in->watchdog_ms;
  uint8_t i;
  out[0] = 0;
  out[1] = 0;
  if (!in->armed) {
    s->mode = BB_MODE_DISARMED;
    return;
  }
  if (in->tilt_fault) {
    s->mode = BB_MODE_TILT;
    return;
  }
  if (!in->have_cmd) {
    s->mode = BB_MODE_IDLE;
    return;
  }
  if (in->cmd_age_ms > timeout) {
    if (prev == BB_MODE_HOLD) {
      ++s->timeouts;
    }
    s->mode = BB_MODE_IDLE;
    return;
  }
  if (enabled && in->cmd_age_ms > c->after_ms) {
    float duty = 1e-6f * ((float)c->k_tilt * in->tilt_rad + (float)c->k_rate * in->rate_radps +
                          (float)c->k_wheel * in->wheel_cps);
    int16_t pwm = bb_duty_to_pwm(duty, c->dead_zone);
    if (prev != BB_MODE_HOLD) {
      ++s->entries;
    }
    s->mode = BB_MODE_HOLD;
    s->hold_pwm[0] = pwm;
    s->hold_pwm[1] = pwm;
    out[0] = pwm;
    out[1] = pwm;
    return;
  }
  if (prev == BB_MODE_HOLD) {
    ++s->handbacks;
    s->blend = c->handback_ticks;
    s->mode = s->blend > 0 ? BB_MODE_HANDBACK : BB_MODE_HOST;
  }
  if (s->mode == BB_MODE_HANDBACK && s->blend > 0) {
    int32_t n = (int32_t)c->handback_ticks + 1;
    for (i = 0; i < 2; ++i) {
      out[i] = (int16_t)(in->cmd_pwm[i] +
                         tdiv(((int32_t)s->hold_pwm[i] - in->cmd_pwm[i]) * s->blend, n));
    }
    --s->blend; /* HOST from the next tick once the blend is used up */
    return;
  }
  s->mode = BB_MODE_HOST;
  out[0] = in->cmd_pwm[0];
  out[1] = in->cmd_pwm[1];
}
