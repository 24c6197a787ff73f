/*
 * Board configuration of the balancebot firmware (Arduino Mega 2560 + L298N + MPU6050).
 * Wiring table: docs/hardware.md. Change the signs here when a motor or encoder runs backwards.
 */
#ifndef BALANCEBOT_CONFIG_H
#define BALANCEBOT_CONFIG_H

#define FIRMWARE_VERSION 0x0200u /* protocol v2: ARM, HOLD_CONFIG, hold mode */
#define SERIAL_BAUD 115200UL

/* L298N: ENA/ENB are PWM inputs (jumpers removed), IN1..IN4 select the direction. Pins 9 and 10
 * are Timer2 outputs (OC2B/OC2A), so Timer1 stays free for the sample tick. */
#define PIN_ENA 9   /* left motor PWM */
#define PIN_IN1 22  /* left motor direction A */
#define PIN_IN2 23  /* left motor direction B */
#define PIN_ENB 10  /* right motor PWM */
#define PIN_IN3 24  /* right motor direction A */
#define PIN_IN4 25  /* right motor direction B */
#define MOTOR_L_SIGN 1
#define MOTOR_R_SIGN 1

/* Quadrature encoders, both channels on external interrupts (x4 decoding). The port/bit pairs
 * are the AVR pins behind the Arduino numbers (pin 2 = PE4, 3 = PE5, 18 = PD3, 19 = PD2). */
#define PIN_ENC_L_A 2
#define PIN_ENC_L_B 3
#define PIN_ENC_R_A 18
#define PIN_ENC_R_B 19
#define ENC_L_READ() ((uint8_t)(((PINE >> 4) & 1u) << 1 | ((PINE >> 5) & 1u)))
#define ENC_R_READ() ((uint8_t)(((PIND >> 3) & 1u) << 1 | ((PIND >> 2) & 1u)))
#define ENC_L_SIGN 1
#define ENC_R_SIGN (-1) /* the right motor is mounted mirrored */

/* MPU6050 on the Mega's I2C pins (SDA 20, SCL 21), AD0 low. */
#define MPU_ADDR 0x68
#define I2C_CLOCK_HZ 400000UL
#define I2C_TIMEOUT_US 3000u

/* Body axes from chip axes for the on-board tilt estimate: pitch = atan2(-a_x, a_z), rate = g_y
 * (REP-103: x forward, y left, z up; chip X forward, Z up). Must match the bridge's
 * imu_axis_map parameter. */
#define IMU_AX_INDEX 0
#define IMU_AX_SIGN 1
#define IMU_AZ_INDEX 2
#define IMU_AZ_SIGN 1
#define IMU_GY_INDEX 1
#define IMU_GY_SIGN 1
#define TILT_ALPHA 0.98f /* complementary filter weight of the integrated gyro */

/* Defaults until the host sends CONFIG (same as the bridge's defaults). */
#define DEFAULT_RATE_HZ 100u
#define DEFAULT_ACCEL_RANGE_G 4u
#define DEFAULT_GYRO_RANGE_DPS 500u
#define DEFAULT_WATCHDOG_MS 100u
#define DEFAULT_FALL_LIMIT_CDEG 4500u
#define DEFAULT_DLPF 3u

#define HELLO_PERIOD_MS 500u
#define HOST_ALIVE_MS 500u

#endif /* BALANCEBOT_CONFIG_H */
