/* bbproto.c: see bbproto.h. Byte-wise little-endian serialization, portable to AVR and x86. */
#include "bbproto.h"

#include <string.h>

uint16_t bb_crc16(const uint8_t *data, size_t len) {
  uint16_t crc = 0xFFFFu;
  size_t i;
  uint8_t bit;
  for (i = 0; i < len; ++i) {
    crc ^= (uint16_t)((uint16_t)data[i] << 8);
    for (bit = 0; bit < 8; ++bit) {
      if (crc & 0x8000u) {
        crc = (uint16_t)((crc << 1) ^ 0x1021u);
      } else {
        crc = (uint16_t)(crc << 1);
      }
    }
  }
  return crc;
}

size_t bb_cobs_encode(const uint8_t *in, size_t len, uint8_t *out) {
  size_t read = 0;
  size_t write = 1;
  size_t code_pos = 0;
  uint8_t code = 1;
  while (read < len) {
    if (in[read] == 0) {
      out[code_pos] = code;
      code = 1;
      code_pos = write++;
      ++read;
    } else {
      out[write++] = in[read++];
      ++code;
      if (code == 0xFF && read < len) {
        out[code_pos] = code;
        code = 1;
        code_pos = write++;
      }
    }
  }
  out[code_pos] = code;
  return write;
}

int bb_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t out_cap) {
  size_t read = 0;
  size_t write = 0;
  uint8_t code;
  uint8_t i;
  while (read < len) {
    code = in[read++];
    if (code == 0) {
      return -1;
    }
    if (read + (size_t)(code - 1u) > len) {
      return -1;
    }
    for (i = 1; i < code; ++i) {
      if (in[read] == 0 || write >= out_cap) {
        return -1;
      }
      out[write++] = in[read++];
    }
    if (code != 0xFF && read < len) {
      if (write >= out_cap) {
        return -1;
      }
      out[write++] = 0;
    }
  }
  return (int)write;
}

static void put_u16(uint8_t *p, uint16_t v) {
  p[0] = (uint8_t)(v & 0xFFu);
  p[1] = (uint8_t)(v >> 8);
}

static void put_u32(uint8_t *p, uint32_t v) {
  p[0] = (uint8_t)(v & 0xFFu);
  p[1] = (uint8_t)((v >> 8) & 0xFFu);
  p[2] = (uint8_t)((v >> 16) & 0xFFu);
  p[3] = (uint8_t)(v >> 24);
}

static uint16_t get_u16(const uint8_t *p) {
  return (uint16_t)((uint16_t)p[0] | (uint16_t)((uint16_t)p[1] << 8));
}

static uint32_t get_u32(const uint8_t *p) {
  return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static void put_config(uint8_t *p, const bb_config_t *c) {
  put_u16(p, c->rate_hz);
  p[2] = c->accel_range_g;
  put_u16(p + 3, c->gyro_range_dps);
  put_u16(p + 5, c->watchdog_ms);
  put_u16(p + 7, c->fall_limit_cdeg);
  p[9] = c->dlpf;
}

static void put_hold(uint8_t *p, const bb_hold_config_t *c) {
  put_u32(p, (uint32_t)c->k_tilt);
  put_u32(p + 4, (uint32_t)c->k_rate);
  put_u32(p + 8, (uint32_t)c->k_wheel);
  put_u16(p + 12, c->after_ms);
  put_u16(p + 14, c->timeout_ms);
  p[16] = c->handback_ticks;
  p[17] = c->dead_zone;
}

static void get_hold(const uint8_t *p, bb_hold_config_t *c) {
  c->k_tilt = (int32_t)get_u32(p);
  c->k_rate = (int32_t)get_u32(p + 4);
  c->k_wheel = (int32_t)get_u32(p + 8);
  c->after_ms = get_u16(p + 12);
  c->timeout_ms = get_u16(p + 14);
  c->handback_ticks = p[16];
  c->dead_zone = p[17];
}

static void get_config(const uint8_t *p, bb_config_t *c) {
  c->rate_hz = get_u16(p);
  c->accel_range_g = p[2];
  c->gyro_range_dps = get_u16(p + 3);
  c->watchdog_ms = get_u16(p + 5);
  c->fall_limit_cdeg = get_u16(p + 7);
  c->dlpf = p[9];
}

uint8_t bb_payload_size(uint8_t type) {
  switch (type) {
    case BB_SENSOR: return 35;
    case BB_HEARTBEAT_ECHO: return 8;
    case BB_CONFIG_ACK: return 13;
    case BB_FAULT: return 6;
    case BB_HELLO: return 3;
    case BB_PWM: return 6;
    case BB_HEARTBEAT: return 4;
    case BB_CONFIG: return 10;
    case BB_ARM: return 1;
    case BB_HOLD_CONFIG: return 18;
    case BB_HOLD_ACK: return 21;
    default: return 0;
  }
}

size_t bb_pack_raw(const bb_frame_t *f, uint8_t *raw) {
  uint8_t *p = raw + BB_HEADER_BYTES;
  uint8_t n = bb_payload_size(f->type);
  uint8_t i;
  size_t body;
  if (n == 0) {
    return 0;
  }
  raw[0] = (uint8_t)BB_PROTOCOL_VERSION;
  raw[1] = f->type;
  put_u16(raw + 2, f->seq);
  switch (f->type) {
    case BB_SENSOR:
      put_u32(p, f->u.sensor.t_us);
      for (i = 0; i < 3; ++i) {
        put_u16(p + 4 + 2 * i, (uint16_t)f->u.sensor.accel[i]);
        put_u16(p + 10 + 2 * i, (uint16_t)f->u.sensor.gyro[i]);
      }
      put_u32(p + 16, (uint32_t)f->u.sensor.enc[0]);
      put_u32(p + 20, (uint32_t)f->u.sensor.enc[1]);
      p[24] = f->u.sensor.status;
      p[25] = f->u.sensor.faults;
      put_u16(p + 26, f->u.sensor.last_cmd_seq);
      put_u16(p + 28, f->u.sensor.rx_errors);
      p[30] = f->u.sensor.mode;
      put_u16(p + 31, f->u.sensor.hold_entries);
      put_u16(p + 33, f->u.sensor.hold_handbacks);
      break;
    case BB_ARM:
      p[0] = f->u.arm.arm;
      break;
    case BB_HOLD_CONFIG:
      put_hold(p, &f->u.hold_config);
      break;
    case BB_HOLD_ACK:
      put_u16(p, f->u.hold_ack.config_seq);
      p[2] = f->u.hold_ack.result;
      put_hold(p + 3, &f->u.hold_ack.config);
      break;
    case BB_HEARTBEAT_ECHO:
      put_u32(p, f->u.heartbeat_echo.token);
      put_u32(p + 4, f->u.heartbeat_echo.t_us);
      break;
    case BB_CONFIG_ACK:
      put_u16(p, f->u.config_ack.config_seq);
      p[2] = f->u.config_ack.result;
      put_config(p + 3, &f->u.config_ack.config);
      break;
    case BB_FAULT:
      p[0] = f->u.fault.faults;
      p[1] = f->u.fault.raised;
      put_u32(p + 2, f->u.fault.t_us);
      break;
    case BB_HELLO:
      p[0] = f->u.hello.reset_cause;
      put_u16(p + 1, f->u.hello.firmware_version);
      break;
    case BB_PWM:
      put_u16(p, (uint16_t)f->u.pwm.left);
      put_u16(p + 2, (uint16_t)f->u.pwm.right);
      put_u16(p + 4, f->u.pwm.sensor_seq);
      break;
    case BB_HEARTBEAT:
      put_u32(p, f->u.heartbeat.token);
      break;
    case BB_CONFIG:
      put_config(p, &f->u.config);
      break;
    default:
      return 0;
  }
  body = BB_HEADER_BYTES + n;
  put_u16(raw + body, bb_crc16(raw, body));
  return body + BB_CRC_BYTES;
}

size_t bb_encode(const bb_frame_t *f, uint8_t *wire) {
  uint8_t raw[BB_MAX_FRAME];
  size_t n = bb_pack_raw(f, raw);
  size_t w;
  if (n == 0) {
    return 0;
  }
  w = bb_cobs_encode(raw, n, wire);
  wire[w] = 0;
  return w + 1;
}

uint8_t bb_parse_raw(const uint8_t *raw, size_t len, bb_frame_t *f) {
  const uint8_t *p = raw + BB_HEADER_BYTES;
  size_t body;
  uint8_t n;
  uint8_t i;
  if (len < BB_HEADER_BYTES + BB_CRC_BYTES) {
    return BB_ERR_LENGTH;
  }
  body = len - BB_CRC_BYTES;
  if (get_u16(raw + body) != bb_crc16(raw, body)) {
    return BB_ERR_CRC;
  }
  if (raw[0] != BB_PROTOCOL_VERSION) {
    return BB_ERR_VERSION;
  }
  n = bb_payload_size(raw[1]);
  if (n == 0) {
    return BB_ERR_TYPE;
  }
  if (body != (size_t)BB_HEADER_BYTES + n) {
    return BB_ERR_LENGTH;
  }
  f->type = raw[1];
  f->seq = get_u16(raw + 2);
  switch (f->type) {
    case BB_SENSOR:
      f->u.sensor.t_us = get_u32(p);
      for (i = 0; i < 3; ++i) {
        f->u.sensor.accel[i] = (int16_t)get_u16(p + 4 + 2 * i);
        f->u.sensor.gyro[i] = (int16_t)get_u16(p + 10 + 2 * i);
      }
      f->u.sensor.enc[0] = (int32_t)get_u32(p + 16);
      f->u.sensor.enc[1] = (int32_t)get_u32(p + 20);
      f->u.sensor.status = p[24];
      f->u.sensor.faults = p[25];
      f->u.sensor.last_cmd_seq = get_u16(p + 26);
      f->u.sensor.rx_errors = get_u16(p + 28);
      f->u.sensor.mode = p[30];
      f->u.sensor.hold_entries = get_u16(p + 31);
      f->u.sensor.hold_handbacks = get_u16(p + 33);
      break;
    case BB_ARM:
      f->u.arm.arm = p[0];
      break;
    case BB_HOLD_CONFIG:
      get_hold(p, &f->u.hold_config);
      break;
    case BB_HOLD_ACK:
      f->u.hold_ack.config_seq = get_u16(p);
      f->u.hold_ack.result = p[2];
      get_hold(p + 3, &f->u.hold_ack.config);
      break;
    case BB_HEARTBEAT_ECHO:
      f->u.heartbeat_echo.token = get_u32(p);
      f->u.heartbeat_echo.t_us = get_u32(p + 4);
      break;
    case BB_CONFIG_ACK:
      f->u.config_ack.config_seq = get_u16(p);
      f->u.config_ack.result = p[2];
      get_config(p + 3, &f->u.config_ack.config);
      break;
    case BB_FAULT:
      f->u.fault.faults = p[0];
      f->u.fault.raised = p[1];
      f->u.fault.t_us = get_u32(p + 2);
      break;
    case BB_HELLO:
      f->u.hello.reset_cause = p[0];
      f->u.hello.firmware_version = get_u16(p + 1);
      break;
    case BB_PWM:
      f->u.pwm.left = (int16_t)get_u16(p);
      f->u.pwm.right = (int16_t)get_u16(p + 2);
      f->u.pwm.sensor_seq = get_u16(p + 4);
      break;
    case BB_HEARTBEAT:
      f->u.heartbeat.token = get_u32(p);
      break;
    case BB_CONFIG:
      get_config(p, &f->u.config);
      break;
    default:
      return BB_ERR_TYPE;
  }
  return BB_OK;
}

uint8_t bb_decode(const uint8_t *wire, size_t len, bb_frame_t *f) {
  uint8_t raw[BB_MAX_WIRE];
  int n = bb_cobs_decode(wire, len, raw, sizeof raw);
  if (n < 0) {
    return BB_ERR_COBS;
  }
  return bb_parse_raw(raw, (size_t)n, f);
}

void bb_decoder_init(bb_decoder_t *d) {
  memset(d, 0, sizeof *d);
}

uint8_t bb_decoder_feed(bb_decoder_t *d, uint8_t byte, bb_frame_t *out) {
  uint8_t r;
  if (byte != 0) {
    if (d->overflow) {
      return 0;
    }
    if (d->len >= BB_MAX_WIRE) {
      d->overflow = 1;
      d->len = 0;
      ++d->stats.overflows;
      return 0;
    }
    d->buf[d->len++] = byte;
    return 0;
  }
  if (d->overflow || d->len == 0) {
    d->overflow = 0;
    d->len = 0;
    return 0;
  }
  r = bb_decode(d->buf, d->len, out);
  d->len = 0;
  switch (r) {
    case BB_OK: ++d->stats.frames; return 1;
    case BB_ERR_COBS: ++d->stats.cobs_errors; break;
    case BB_ERR_LENGTH: ++d->stats.length_errors; break;
    case BB_ERR_CRC: ++d->stats.crc_errors; break;
    case BB_ERR_VERSION: ++d->stats.version_errors; break;
    default: ++d->stats.type_errors; break;
  }
  return 0;
}

uint8_t bb_config_check(const bb_config_t *c) {
  if (c->rate_hz != 50 && c->rate_hz != 100 && c->rate_hz != 200) {
    return BB_ACK_BAD_RATE;
  }
  if (c->accel_range_g != 2 && c->accel_range_g != 4 && c->accel_range_g != 8 &&
      c->accel_range_g != 16) {
    return BB_ACK_BAD_ACCEL_RANGE;
  }
  if (c->gyro_range_dps != 250 && c->gyro_range_dps != 500 && c->gyro_range_dps != 1000 &&
      c->gyro_range_dps != 2000) {
    return BB_ACK_BAD_GYRO_RANGE;
  }
  if (c->watchdog_ms < 10 || c->watchdog_ms > 1000) {
    return BB_ACK_BAD_WATCHDOG;
  }
  if (c->fall_limit_cdeg < 500 || c->fall_limit_cdeg > 9000) {
    return BB_ACK_BAD_FALL_LIMIT;
  }
  if (c->dlpf > 6) {
    return BB_ACK_BAD_DLPF;
  }
  return BB_ACK_OK;
}

uint8_t bb_hold_check(const bb_hold_config_t *c) {
  if (c->after_ms != 0 &&
      !(c->after_ms >= 10 && c->after_ms < c->timeout_ms && c->timeout_ms <= BB_HOLD_TIMEOUT_MAX_MS)) {
    return BB_ACK_BAD_HOLD_TIMING;
  }
  if (c->handback_ticks > BB_HOLD_HANDBACK_MAX || c->dead_zone > 200) {
    return BB_ACK_BAD_HOLD_TIMING;
  }
  if (c->k_tilt > BB_HOLD_GAIN_MAX || c->k_tilt < -BB_HOLD_GAIN_MAX ||
      c->k_rate > BB_HOLD_GAIN_MAX || c->k_rate < -BB_HOLD_GAIN_MAX ||
      c->k_wheel > BB_HOLD_GAIN_MAX || c->k_wheel < -BB_HOLD_GAIN_MAX) {
    return BB_ACK_BAD_HOLD_GAIN;
  }
  return BB_ACK_OK;
}
