/*
 * bbproto: the balancebot serial protocol in portable C99 (AVR and host gcc).
 *
 * Wire format (see docs/serial-protocol.md; Python twin: balancebot_bridge/protocol.py):
 *   COBS( version:u8 | type:u8 | seq:u16 | payload | crc16:u16 ) 0x00
 * little-endian fields; CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over version..payload.
 * No dynamic memory, no Arduino dependency; every decoder failure is counted, never fatal.
 */
#ifndef BBPROTO_H
#define BBPROTO_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define BB_PROTOCOL_VERSION 2u
#define BB_HEADER_BYTES 4u
#define BB_CRC_BYTES 2u
#define BB_MAX_FRAME 64u                       /* unencoded: header + payload + CRC */
#define BB_MAX_WIRE (BB_MAX_FRAME + BB_MAX_FRAME / 254u + 2u)
#define BB_PWM_MAX 255

enum bb_type {
  BB_SENSOR = 0x01,
  BB_HEARTBEAT_ECHO = 0x02,
  BB_CONFIG_ACK = 0x03,
  BB_FAULT = 0x04,
  BB_HELLO = 0x05,
  BB_HOLD_ACK = 0x06,
  BB_PWM = 0x11,
  BB_HEARTBEAT = 0x12,
  BB_CONFIG = 0x13,
  BB_ARM = 0x14,
  BB_HOLD_CONFIG = 0x15
};

enum bb_status_bits {
  BB_ST_MOTORS_ENABLED = 0x01,
  BB_ST_IMU_OK = 0x02,
  BB_ST_CONFIGURED = 0x04,
  BB_ST_HOST_ALIVE = 0x08,
  BB_ST_ARMED = 0x10,
  BB_ST_HOLD = 0x20
};

enum bb_fault_bits {
  BB_F_WATCHDOG = 0x01,
  BB_F_TILT = 0x02,
  BB_F_IMU = 0x04,
  BB_F_OVERRUN = 0x08,
  BB_F_RX_ERROR = 0x10,
  BB_F_CONFIG_REJECTED = 0x20
};

enum bb_result {                              /* decoder results (0 = frame accepted) */
  BB_OK = 0,
  BB_ERR_COBS = 1,
  BB_ERR_LENGTH = 2,
  BB_ERR_CRC = 3,
  BB_ERR_VERSION = 4,
  BB_ERR_TYPE = 5,
  BB_ERR_OVERFLOW = 6
};

enum bb_ack_result {
  BB_ACK_OK = 0,
  BB_ACK_BAD_RATE = 1,
  BB_ACK_BAD_ACCEL_RANGE = 2,
  BB_ACK_BAD_GYRO_RANGE = 3,
  BB_ACK_BAD_WATCHDOG = 4,
  BB_ACK_BAD_FALL_LIMIT = 5,
  BB_ACK_BAD_DLPF = 6,
  BB_ACK_BAD_HOLD_TIMING = 7,
  BB_ACK_BAD_HOLD_GAIN = 8,
  BB_ACK_NOT_CONFIGURED = 9
};

#define BB_HOLD_GAIN_MAX 100000000L
#define BB_HOLD_TIMEOUT_MAX_MS 5000u
#define BB_HOLD_HANDBACK_MAX 50u

typedef struct {
  uint32_t t_us;
  int16_t accel[3];
  int16_t gyro[3];
  int32_t enc[2];
  uint8_t status;
  uint8_t faults;
  uint16_t last_cmd_seq;
  uint16_t rx_errors;
  uint8_t mode;            /* enum bb_mode (bbhold.h) */
  uint16_t hold_entries;   /* wrapping */
  uint16_t hold_handbacks; /* wrapping */
} bb_sensor_t;

typedef struct {
  int16_t left;
  int16_t right;
  uint16_t sensor_seq;
} bb_pwm_t;

typedef struct {
  uint32_t token;
} bb_heartbeat_t;

typedef struct {
  uint32_t token;
  uint32_t t_us;
} bb_heartbeat_echo_t;

typedef struct {
  uint16_t rate_hz;
  uint8_t accel_range_g;
  uint16_t gyro_range_dps;
  uint16_t watchdog_ms;
  uint16_t fall_limit_cdeg;
  uint8_t dlpf;
} bb_config_t;

typedef struct {
  uint16_t config_seq;
  uint8_t result;
  bb_config_t config;
} bb_config_ack_t;

typedef struct {
  uint8_t faults;
  uint8_t raised;
  uint32_t t_us;
} bb_fault_t;

typedef struct {
  uint8_t reset_cause;
  uint16_t firmware_version;
} bb_hello_t;

typedef struct {
  uint8_t arm;
} bb_arm_t;

typedef struct {            /* gains in micro-duty per rad, per rad/s, per count/s */
  int32_t k_tilt;
  int32_t k_rate;
  int32_t k_wheel;
  uint16_t after_ms;        /* 0: hold off */
  uint16_t timeout_ms;
  uint8_t handback_ticks;
  uint8_t dead_zone;
} bb_hold_config_t;

typedef struct {
  uint16_t config_seq;
  uint8_t result;
  bb_hold_config_t config;
} bb_hold_ack_t;

typedef struct {
  uint8_t type;
  uint16_t seq;
  union {
    bb_sensor_t sensor;
    bb_pwm_t pwm;
    bb_heartbeat_t heartbeat;
    bb_heartbeat_echo_t heartbeat_echo;
    bb_config_t config;
    bb_config_ack_t config_ack;
    bb_fault_t fault;
    bb_hello_t hello;
    bb_arm_t arm;
    bb_hold_config_t hold_config;
    bb_hold_ack_t hold_ack;
  } u;
} bb_frame_t;

typedef struct {
  uint32_t frames;
  uint32_t crc_errors;
  uint32_t cobs_errors;
  uint32_t length_errors;
  uint32_t version_errors;
  uint32_t type_errors;
  uint32_t overflows;
} bb_stats_t;

typedef struct {
  uint8_t buf[BB_MAX_WIRE];
  uint8_t len;
  uint8_t overflow;
  bb_stats_t stats;
} bb_decoder_t;

/* CRC-16/CCITT-FALSE; check value of "123456789" is 0x29B1. */
uint16_t bb_crc16(const uint8_t *data, size_t len);

/* COBS encode: out needs len + len / 254 + 1 bytes; returns the encoded length (no 0x00). */
size_t bb_cobs_encode(const uint8_t *in, size_t len, uint8_t *out);

/* COBS decode of one frame without its delimiter; returns the decoded length or -1. */
int bb_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t out_cap);

/* Payload length of a frame type, 0 for an unknown type. */
uint8_t bb_payload_size(uint8_t type);

/* Header + payload + CRC of f into raw (>= BB_MAX_FRAME bytes); returns its length, 0 on error. */
size_t bb_pack_raw(const bb_frame_t *f, uint8_t *raw);

/* Complete wire bytes (COBS + 0x00) into wire (>= BB_MAX_WIRE bytes); returns length, 0 on error. */
size_t bb_encode(const bb_frame_t *f, uint8_t *wire);

/* Check and unpack a COBS-decoded frame; returns a bb_result. */
uint8_t bb_parse_raw(const uint8_t *raw, size_t len, bb_frame_t *f);

/* Check and unpack the wire bytes of one frame (without the 0x00); returns a bb_result. */
uint8_t bb_decode(const uint8_t *wire, size_t len, bb_frame_t *f);

void bb_decoder_init(bb_decoder_t *d);

/* Feed one byte; returns 1 and fills *out when it completed a valid frame, else 0. */
uint8_t bb_decoder_feed(bb_decoder_t *d, uint8_t byte, bb_frame_t *out);

/* Validate a configuration (same rules as ConfigFrame.check in Python); returns bb_ack_result. */
uint8_t bb_config_check(const bb_config_t *c);

/* Validate a hold configuration (HoldConfigFrame.check in Python); returns bb_ack_result. */
uint8_t bb_hold_check(const bb_hold_config_t *c);

#ifdef __cplusplus
}
#endif

#endif /* BBPROTO_H */
