/*
 * balancebot firmware for the Arduino Mega 2560: MPU6050 + two encoders + L298N behind the
 * binary COBS/CRC protocol of docs/serial-protocol.md (codec in bbproto.c, shared with the host).
 *
 * The control law runs on the host (ROS 2 graph); this sketch samples the sensors on a Timer1
 * tick (100 Hz by default), streams SENSOR frames and applies PWM frames once ARMed (it boots
 * disarmed; CONFIG and ARM 0 disarm at once). Without the host: when no fresh PWM frame arrived
 * for hold_after_ms the on-board hold law (bbhold.c, gains from HOLD_CONFIG) balances on the
 * complementary-filter tilt, the gyro rate and the encoder rates, and hands back with a blend
 * when commands resume; motors off when the newest PWM is older than the hold timeout (or the
 * CONFIG watchdog when hold is off) and when |tilt| exceeds the fall limit. The AVR hardware
 * watchdog (250 ms) resets the board if the loop ever hangs; HELLO reports the cause.
 */
#include <Arduino.h>
#include <Wire.h>
#include <avr/interrupt.h>
#include <avr/wdt.h>
#include <math.h>
#include <util/atomic.h>

#include "bbhold.h"
#include "bbproto.h"
#include "config.h"

/* ------------------------------------------------------------------ reset cause (MCUSR) */
uint8_t g_mcusr __attribute__((section(".noinit")));
void save_mcusr(void) __attribute__((naked, used, section(".init3")));
void save_mcusr(void) {
  g_mcusr = MCUSR;
  MCUSR = 0;
  wdt_disable(); /* a WDT reset leaves the watchdog running: stop it before setup() */
}

/* ---------------------------------------------------------------------------- state */
static bb_config_t g_cfg;
static bb_decoder_t g_dec;
static uint16_t g_tx_seq = 0;
static uint8_t g_configured = 0;
static uint8_t g_armed = 0;
static bb_hold_config_t g_hold_cfg = {0, 0, 0, 0, 1500u, 5u, 0u}; /* hold off until HOLD_CONFIG */
static bb_hold_state_t g_hold;
static int16_t g_out[2] = {0, 0};   /* PWM the motors get (after arming, hold and failsafes) */
static int32_t g_prev_enc[2] = {0, 0};
static float g_rate = 0.0f;         /* gyro pitch rate, rad/s */
static float g_wheel_cps = 0.0f;    /* mean encoder rate, counts/s */
static uint8_t g_faults = BB_F_WATCHDOG; /* no command yet: motors off */
static uint8_t g_imu_ok = 0;
static uint16_t g_last_cmd_seq = 0;
static uint32_t g_last_cmd_ms = 0;
static uint8_t g_have_cmd = 0;
static uint32_t g_last_hb_ms = 0;
static uint8_t g_have_hb = 0;
static uint32_t g_last_hello_ms = 0;
static uint32_t g_rx_errors_seen = 0;
static int16_t g_pwm_cmd[2] = {0, 0};
static float g_pitch = 0.0f;
static uint8_t g_pitch_init = 0;
static float g_accel_lsb_per_g = 8192.0f;
static float g_gyro_lsb_per_dps = 65.5f;

static volatile uint8_t g_ticks = 0;
static volatile int32_t g_enc[2] = {0, 0};
static volatile uint8_t g_enc_state[2] = {0, 0};

/* ------------------------------------------------------------------------- transport */
static void send_frame(bb_frame_t *f) {
  uint8_t wire[BB_MAX_WIRE];
  size_t n;
  f->seq = g_tx_seq++;
  n = bb_encode(f, wire);
  if (n > 0) {
    Serial.write(wire, n);
  }
}

static void send_hello(void) {
  bb_frame_t f;
  f.type = BB_HELLO;
  f.u.hello.reset_cause = g_mcusr;
  f.u.hello.firmware_version = FIRMWARE_VERSION;
  send_frame(&f);
}

static void set_faults(uint8_t faults) {
  bb_frame_t f;
  if (faults == g_faults) {
    return;
  }
  f.type = BB_FAULT;
  f.u.fault.faults = faults;
  f.u.fault.raised = (uint8_t)(faults & (uint8_t)~g_faults);
  f.u.fault.t_us = micros();
  g_faults = faults;
  send_frame(&f);
}

/* ---------------------------------------------------------------------------- motors */
static void drive(int16_t pwm, uint8_t pin_en, uint8_t pin_a, uint8_t pin_b) {
  if (pwm > 0) {
    digitalWrite(pin_a, HIGH);
    digitalWrite(pin_b, LOW);
  } else if (pwm < 0) {
    digitalWrite(pin_a, LOW);
    digitalWrite(pin_b, HIGH);
  } else {
    digitalWrite(pin_a, LOW);
    digitalWrite(pin_b, LOW);
  }
  analogWrite(pin_en, pwm < 0 ? -pwm : pwm);
}

/* One step of the mode machine (bbhold.c) with the latest inputs, then drive the motors. */
static void motors_apply(void) {
  bb_hold_in_t in;
  in.armed = g_armed;
  in.tilt_fault = (uint8_t)((g_faults & BB_F_TILT) != 0);
  in.have_cmd = g_have_cmd;
  in.cmd_age_ms = millis() - g_last_cmd_ms;
  in.cmd_pwm[0] = g_pwm_cmd[0];
  in.cmd_pwm[1] = g_pwm_cmd[1];
  in.tilt_rad = g_pitch;
  in.rate_radps = g_rate;
  in.wheel_cps = g_wheel_cps;
  in.watchdog_ms = g_cfg.watchdog_ms;
  bb_hold_step(&g_hold_cfg, &g_hold, &in, g_out);
  drive((int16_t)(MOTOR_L_SIGN * g_out[0]), PIN_ENA, PIN_IN1, PIN_IN2);
  drive((int16_t)(MOTOR_R_SIGN * g_out[1]), PIN_ENB, PIN_IN3, PIN_IN4);
}

static uint16_t motor_timeout_ms(void) {
  return g_hold_cfg.after_ms > 0 ? g_hold_cfg.timeout_ms : g_cfg.watchdog_ms;
}

static void disarm(void) {
  g_armed = 0;
  g_have_cmd = 0;
  set_faults((uint8_t)(g_faults | BB_F_WATCHDOG));
  motors_apply();
}

/* -------------------------------------------------------------------------- encoders */
static const int8_t QDEC[16] = {0, -1, 1, 0, 1, 0, 0, -1, -1, 0, 0, 1, 0, 1, -1, 0};

static void enc_left_isr(void) {
  uint8_t s = (uint8_t)((g_enc_state[0] << 2) | ENC_L_READ());
  g_enc[0] += QDEC[s & 0x0Fu];
  g_enc_state[0] = (uint8_t)(s & 0x03u);
}

static void enc_right_isr(void) {
  uint8_t s = (uint8_t)((g_enc_state[1] << 2) | ENC_R_READ());
  g_enc[1] += QDEC[s & 0x0Fu];
  g_enc_state[1] = (uint8_t)(s & 0x03u);
}

/* ------------------------------------------------------------------- sample tick (T1) */
ISR(TIMER1_COMPA_vect) {
  if (g_ticks < 255) {
    ++g_ticks;
  }
}

static void tick_start(uint16_t rate_hz) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    TCCR1A = 0;
    TCCR1B = 0;
    TCNT1 = 0;
    OCR1A = (uint16_t)(F_CPU / 64UL / rate_hz - 1UL); /* 100 Hz: 2499 */
    TCCR1B = (uint8_t)(_BV(WGM12) | _BV(CS11) | _BV(CS10)); /* CTC, clk/64 */
    TIMSK1 = _BV(OCIE1A);
  }
}

/* --------------------------------------------------------------------------- MPU6050 */
static uint8_t mpu_write(uint8_t reg, uint8_t value) {
  Wire.beginTransmission(MPU_ADDR);
  Wire.write(reg);
  Wire.write(value);
  return (uint8_t)(Wire.endTransmission() == 0);
}

static uint8_t mpu_configure(const bb_config_t *c) {
  uint8_t afs = 0;
  uint8_t gfs = 0;
  uint8_t ok = 1;
  switch (c->accel_range_g) {
    case 2: afs = 0; g_accel_lsb_per_g = 16384.0f; break;
    case 4: afs = 1; g_accel_lsb_per_g = 8192.0f; break;
    case 8: afs = 2; g_accel_lsb_per_g = 4096.0f; break;
    default: afs = 3; g_accel_lsb_per_g = 2048.0f; break;
  }
  switch (c->gyro_range_dps) {
    case 250: gfs = 0; g_gyro_lsb_per_dps = 131.0f; break;
    case 500: gfs = 1; g_gyro_lsb_per_dps = 65.5f; break;
    case 1000: gfs = 2; g_gyro_lsb_per_dps = 32.8f; break;
    default: gfs = 3; g_gyro_lsb_per_dps = 16.4f; break;
  }
  ok &= mpu_write(0x6B, 0x01);                      /* PWR_MGMT_1: wake, PLL on gyro X */
  ok &= mpu_write(0x19, 0x00);                      /* SMPLRT_DIV: 1 kHz internal rate */
  ok &= mpu_write(0x1A, c->dlpf);                   /* CONFIG: DLPF_CFG */
  ok &= mpu_write(0x1B, (uint8_t)(gfs << 3));       /* GYRO_CONFIG: FS_SEL */
  ok &= mpu_write(0x1C, (uint8_t)(afs << 3));       /* ACCEL_CONFIG: AFS_SEL */
  return ok;
}

static uint8_t mpu_read(int16_t accel[3], int16_t gyro[3]) {
  uint8_t buf[14];
  uint8_t i;
  Wire.beginTransmission(MPU_ADDR);
  Wire.write(0x3B); /* ACCEL_XOUT_H .. GYRO_ZOUT_L */
  if (Wire.endTransmission(false) != 0) {
    return 0;
  }
  if (Wire.requestFrom((uint8_t)MPU_ADDR, (uint8_t)14) != 14) {
    return 0;
  }
  for (i = 0; i < 14; ++i) {
    buf[i] = (uint8_t)Wire.read();
  }
  for (i = 0; i < 3; ++i) {
    accel[i] = (int16_t)(((uint16_t)buf[2 * i] << 8) | buf[2 * i + 1]);
    gyro[i] = (int16_t)(((uint16_t)buf[8 + 2 * i] << 8) | buf[9 + 2 * i]);
  }
  return 1;
}

/* ------------------------------------------------------------------------ config/rx */
static void apply_config(const bb_config_t *c) {
  g_cfg = *c;
  g_imu_ok = mpu_configure(&g_cfg);
  tick_start(g_cfg.rate_hz);
  g_pitch_init = 0;
}

static void handle_frame(const bb_frame_t *f) {
  bb_frame_t out;
  uint8_t result;
  switch (f->type) {
    case BB_PWM:
      if (!g_armed || f->u.pwm.left > BB_PWM_MAX || f->u.pwm.left < -BB_PWM_MAX ||
          f->u.pwm.right > BB_PWM_MAX || f->u.pwm.right < -BB_PWM_MAX) {
        return; /* disarmed or out of range: not a valid command */
      }
      g_pwm_cmd[0] = f->u.pwm.left;
      g_pwm_cmd[1] = f->u.pwm.right;
      g_last_cmd_seq = f->seq;
      g_last_cmd_ms = millis();
      g_have_cmd = 1;
      set_faults((uint8_t)(g_faults & (uint8_t)~BB_F_WATCHDOG));
      if (g_hold.mode == BB_MODE_HOST || g_hold.mode == BB_MODE_IDLE) {
        motors_apply(); /* at once, not at the next tick (hold hands back at the tick) */
      }
      break;
    case BB_ARM:
      if (f->u.arm.arm && g_configured) {
        g_armed = 1;
        g_have_cmd = 0; /* motors stay off until the first PWM frame after arming */
        motors_apply();
      } else {
        disarm(); /* e-stop: motors off at once */
      }
      break;
    case BB_HOLD_CONFIG:
      result = bb_hold_check(&f->u.hold_config);
      if (result == BB_ACK_OK) {
        g_hold_cfg = f->u.hold_config;
      }
      out.type = BB_HOLD_ACK;
      out.u.hold_ack.config_seq = f->seq;
      out.u.hold_ack.result = result;
      out.u.hold_ack.config = g_hold_cfg;
      send_frame(&out);
      break;
    case BB_HEARTBEAT:
      g_last_hb_ms = millis();
      g_have_hb = 1;
      out.type = BB_HEARTBEAT_ECHO;
      out.u.heartbeat_echo.token = f->u.heartbeat.token;
      out.u.heartbeat_echo.t_us = micros();
      send_frame(&out);
      break;
    case BB_CONFIG:
      result = bb_config_check(&f->u.config);
      disarm(); /* a (re)configuration always comes back disarmed */
      if (result == BB_ACK_OK) {
        apply_config(&f->u.config);
        g_configured = 1;
        set_faults((uint8_t)(g_faults & (uint8_t)~BB_F_CONFIG_REJECTED));
      } else {
        set_faults((uint8_t)(g_faults | BB_F_CONFIG_REJECTED));
      }
      out.type = BB_CONFIG_ACK;
      out.u.config_ack.config_seq = f->seq;
      out.u.config_ack.result = result;
      out.u.config_ack.config = g_cfg;
      send_frame(&out);
      break;
    default:
      break; /* robot->host types are ignored */
  }
}

static void poll_rx(void) {
  bb_frame_t f;
  while (Serial.available() > 0) {
    if (bb_decoder_feed(&g_dec, (uint8_t)Serial.read(), &f)) {
      handle_frame(&f);
    }
  }
}

static uint32_t rx_error_total(void) {
  const bb_stats_t *s = &g_dec.stats;
  return s->crc_errors + s->cobs_errors + s->length_errors + s->version_errors +
         s->type_errors + s->overflows;
}

/* --------------------------------------------------------------------------- sampling */
static void sample_and_send(uint8_t overrun) {
  bb_frame_t f;
  int16_t accel[3] = {0, 0, 0};
  int16_t gyro[3] = {0, 0, 0};
  uint8_t faults = g_faults;
  uint8_t status = 0;
  uint32_t rx_errors = rx_error_total();
  float dt = 1.0f / (float)g_cfg.rate_hz;
  float limit = (float)g_cfg.fall_limit_cdeg * (float)(M_PI / 18000.0);
  float ax, az, gy, acc_pitch;
  uint32_t t_us = micros();

  g_imu_ok = mpu_read(accel, gyro);
  faults = (uint8_t)(g_imu_ok ? (faults & (uint8_t)~BB_F_IMU) : (faults | BB_F_IMU));
  if (g_imu_ok) {
    ax = (float)(IMU_AX_SIGN * accel[IMU_AX_INDEX]) / g_accel_lsb_per_g;
    az = (float)(IMU_AZ_SIGN * accel[IMU_AZ_INDEX]) / g_accel_lsb_per_g;
    gy = (float)(IMU_GY_SIGN * gyro[IMU_GY_INDEX]) / g_gyro_lsb_per_dps * (float)(M_PI / 180.0);
    acc_pitch = atan2f(-ax, az);
    if (!g_pitch_init) {
      g_pitch = acc_pitch;
      g_pitch_init = 1;
    } else {
      g_pitch = TILT_ALPHA * (g_pitch + gy * dt) + (1.0f - TILT_ALPHA) * acc_pitch;
    }
  }
  if (g_imu_ok) {
    g_rate = gy;
  }
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    f.u.sensor.enc[0] = ENC_L_SIGN * g_enc[0];
    f.u.sensor.enc[1] = ENC_R_SIGN * g_enc[1];
  }
  g_wheel_cps = 0.5f * (float)((f.u.sensor.enc[0] - g_prev_enc[0]) +
                               (f.u.sensor.enc[1] - g_prev_enc[1])) * (float)g_cfg.rate_hz;
  g_prev_enc[0] = f.u.sensor.enc[0];
  g_prev_enc[1] = f.u.sensor.enc[1];
  if (fabsf(g_pitch) > limit || !g_imu_ok) {
    faults |= BB_F_TILT; /* no IMU: we cannot know the tilt, so the motors stay off */
  } else if (fabsf(g_pitch) < 0.5f * limit) {
    faults = (uint8_t)(faults & (uint8_t)~BB_F_TILT);
  }
  faults = (uint8_t)(overrun ? (faults | BB_F_OVERRUN) : (faults & (uint8_t)~BB_F_OVERRUN));
  faults = (uint8_t)(rx_errors != g_rx_errors_seen ? (faults | BB_F_RX_ERROR)
                                                   : (faults & (uint8_t)~BB_F_RX_ERROR));
  g_rx_errors_seen = rx_errors;
  set_faults(faults);
  motors_apply();

  if (g_hold.mode == BB_MODE_HOST || g_hold.mode == BB_MODE_HOLD ||
      g_hold.mode == BB_MODE_HANDBACK) {
    status |= BB_ST_MOTORS_ENABLED;
  }
  if (g_armed) status |= BB_ST_ARMED;
  if (g_hold.mode == BB_MODE_HOLD || g_hold.mode == BB_MODE_HANDBACK) status |= BB_ST_HOLD;
  if (g_imu_ok) status |= BB_ST_IMU_OK;
  if (g_configured) status |= BB_ST_CONFIGURED;
  if (g_have_hb && millis() - g_last_hb_ms < HOST_ALIVE_MS) status |= BB_ST_HOST_ALIVE;

  f.type = BB_SENSOR;
  f.u.sensor.t_us = t_us;
  f.u.sensor.accel[0] = accel[0];
  f.u.sensor.accel[1] = accel[1];
  f.u.sensor.accel[2] = accel[2];
  f.u.sensor.gyro[0] = gyro[0];
  f.u.sensor.gyro[1] = gyro[1];
  f.u.sensor.gyro[2] = gyro[2];
  f.u.sensor.status = status;
  f.u.sensor.faults = g_faults;
  f.u.sensor.last_cmd_seq = g_last_cmd_seq;
  f.u.sensor.rx_errors = (uint16_t)rx_errors;
  f.u.sensor.mode = g_hold.mode;
  f.u.sensor.hold_entries = g_hold.entries;
  f.u.sensor.hold_handbacks = g_hold.handbacks;
  send_frame(&f);
}

/* ------------------------------------------------------------------------ setup/loop */
void setup() {
  uint8_t pins[] = {PIN_IN1, PIN_IN2, PIN_IN3, PIN_IN4, PIN_ENA, PIN_ENB};
  uint8_t i;
  for (i = 0; i < sizeof pins; ++i) {
    pinMode(pins[i], OUTPUT);
    digitalWrite(pins[i], LOW);
  }
  pinMode(PIN_ENC_L_A, INPUT_PULLUP);
  pinMode(PIN_ENC_L_B, INPUT_PULLUP);
  pinMode(PIN_ENC_R_A, INPUT_PULLUP);
  pinMode(PIN_ENC_R_B, INPUT_PULLUP);
  g_enc_state[0] = ENC_L_READ();
  g_enc_state[1] = ENC_R_READ();
  attachInterrupt(digitalPinToInterrupt(PIN_ENC_L_A), enc_left_isr, CHANGE);
  attachInterrupt(digitalPinToInterrupt(PIN_ENC_L_B), enc_left_isr, CHANGE);
  attachInterrupt(digitalPinToInterrupt(PIN_ENC_R_A), enc_right_isr, CHANGE);
  attachInterrupt(digitalPinToInterrupt(PIN_ENC_R_B), enc_right_isr, CHANGE);

  Serial.begin(SERIAL_BAUD);
  Wire.begin();
  Wire.setClock(I2C_CLOCK_HZ);
#if defined(WIRE_HAS_TIMEOUT)
  Wire.setWireTimeout(I2C_TIMEOUT_US, true);
#endif
  bb_decoder_init(&g_dec);
  bb_hold_init(&g_hold);
  g_cfg.rate_hz = DEFAULT_RATE_HZ;
  g_cfg.accel_range_g = DEFAULT_ACCEL_RANGE_G;
  g_cfg.gyro_range_dps = DEFAULT_GYRO_RANGE_DPS;
  g_cfg.watchdog_ms = DEFAULT_WATCHDOG_MS;
  g_cfg.fall_limit_cdeg = DEFAULT_FALL_LIMIT_CDEG;
  g_cfg.dlpf = DEFAULT_DLPF;
  apply_config(&g_cfg);
  wdt_enable(WDTO_250MS);
  send_hello();
  g_last_hello_ms = millis();
}

void loop() {
  uint8_t ticks;
  uint32_t now;
  wdt_reset();
  poll_rx();
  now = millis();
  /* Failsafe 1: no valid PWM frame within the motor timeout (the hold timeout with hold on,
   * else the CONFIG watchdog) -> motors off (checked every loop pass, well within 1 ms). */
  if (!g_have_cmd || now - g_last_cmd_ms > motor_timeout_ms()) {
    if (!(g_faults & BB_F_WATCHDOG)) {
      set_faults((uint8_t)(g_faults | BB_F_WATCHDOG));
      motors_apply();
    }
  }
  if (!g_configured && now - g_last_hello_ms >= HELLO_PERIOD_MS) {
    send_hello();
    g_last_hello_ms = now;
  }
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    ticks = g_ticks;
    g_ticks = 0;
  }
  if (ticks > 0) {
    sample_and_send((uint8_t)(ticks > 1)); /* Failsafe 2 (tilt) runs inside */
  }
}
