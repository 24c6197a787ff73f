/*
 * Host test harness for bbproto.c (gcc -std=c99 -Wall -Wextra -Werror).
 *   test_bbproto VECTORS   check every line of the shared vectors file; exit 1 on any failure
 *   test_bbproto --stdin   for each input line "<wire hex>" print "<result> <type> <seq> <fields>"
 *                          (used by the Python cross-check of the two decoders)
 * Also the hold-mode state machine (bbhold.c) against the "holdseq"/"hold" lines.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../balancebot_fw/bbhold.h"
#include "../balancebot_fw/bbproto.h"

#define MAX_FIELDS 16
#define LINE_MAX_CHARS 4096

static int failures = 0;
static int checks = 0;

static void fail(int lineno, const char *what) {
  ++failures;
  fprintf(stderr, "line %d: %s\n", lineno, what);
}

static int hexval(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

/* Parse hex into out; "-" means empty. Returns the byte count or -1. */
static int parse_hex(const char *s, uint8_t *out, int cap) {
  int n = 0;
  if (strcmp(s, "-") == 0) return 0;
  while (s[0] && s[1]) {
    int hi = hexval(s[0]);
    int lo = hexval(s[1]);
    if (hi < 0 || lo < 0 || n >= cap) return -1;
    out[n++] = (uint8_t)(hi * 16 + lo);
    s += 2;
  }
  return s[0] ? -1 : n;
}

static int parse_fields(char *s, long long *v) {
  int n = 0;
  char *tok = strtok(s, ",");
  while (tok && n < MAX_FIELDS) {
    v[n++] = strtoll(tok, NULL, 10);
    tok = strtok(NULL, ",");
  }
  return n;
}

static int type_from_name(const char *name) {
  static const struct { const char *name; int type; } names[] = {
    {"SENSOR", BB_SENSOR}, {"HEARTBEAT_ECHO", BB_HEARTBEAT_ECHO}, {"CONFIG_ACK", BB_CONFIG_ACK},
    {"FAULT", BB_FAULT}, {"HELLO", BB_HELLO}, {"PWM", BB_PWM}, {"HEARTBEAT", BB_HEARTBEAT},
    {"CONFIG", BB_CONFIG}, {"ARM", BB_ARM}, {"HOLD_CONFIG", BB_HOLD_CONFIG},
    {"HOLD_ACK", BB_HOLD_ACK}};
  size_t i;
  for (i = 0; i < sizeof names / sizeof names[0]; ++i) {
    if (strcmp(names[i].name, name) == 0) return names[i].type;
  }
  return -1;
}

static int result_from_name(const char *name) {
  static const char *names[] = {"OK", "COBS", "LENGTH", "CRC", "VERSION", "TYPE"};
  int i;
  for (i = 0; i < 6; ++i) {
    if (strcmp(names[i], name) == 0) return i;
  }
  return -1;
}

static void hold_from(const long long *v, bb_hold_config_t *c) {
  c->k_tilt = (int32_t)v[0];
  c->k_rate = (int32_t)v[1];
  c->k_wheel = (int32_t)v[2];
  c->after_ms = (uint16_t)v[3];
  c->timeout_ms = (uint16_t)v[4];
  c->handback_ticks = (uint8_t)v[5];
  c->dead_zone = (uint8_t)v[6];
}

static int hold_to(const bb_hold_config_t *c, long long *v) {
  v[0] = c->k_tilt;
  v[1] = c->k_rate;
  v[2] = c->k_wheel;
  v[3] = c->after_ms;
  v[4] = c->timeout_ms;
  v[5] = c->handback_ticks;
  v[6] = c->dead_zone;
  return 7;
}

static void config_from(const long long *v, bb_config_t *c) {
  c->rate_hz = (uint16_t)v[0];
  c->accel_range_g = (uint8_t)v[1];
  c->gyro_range_dps = (uint16_t)v[2];
  c->watchdog_ms = (uint16_t)v[3];
  c->fall_limit_cdeg = (uint16_t)v[4];
  c->dlpf = (uint8_t)v[5];
}

static int config_to(const bb_config_t *c, long long *v) {
  v[0] = c->rate_hz;
  v[1] = c->accel_range_g;
  v[2] = c->gyro_range_dps;
  v[3] = c->watchdog_ms;
  v[4] = c->fall_limit_cdeg;
  v[5] = c->dlpf;
  return 6;
}

/* Flat field list in wire order (same as the Python dataclasses' fields()). */
static int flatten(const bb_frame_t *f, long long *v) {
  int i;
  switch (f->type) {
    case BB_SENSOR:
      v[0] = f->u.sensor.t_us;
      for (i = 0; i < 3; ++i) {
        v[1 + i] = f->u.sensor.accel[i];
        v[4 + i] = f->u.sensor.gyro[i];
      }
      v[7] = f->u.sensor.enc[0];
      v[8] = f->u.sensor.enc[1];
      v[9] = f->u.sensor.status;
      v[10] = f->u.sensor.faults;
      v[11] = f->u.sensor.last_cmd_seq;
      v[12] = f->u.sensor.rx_errors;
      v[13] = f->u.sensor.mode;
      v[14] = f->u.sensor.hold_entries;
      v[15] = f->u.sensor.hold_handbacks;
      return 16;
    case BB_ARM:
      v[0] = f->u.arm.arm;
      return 1;
    case BB_HOLD_CONFIG:
      return hold_to(&f->u.hold_config, v);
    case BB_HOLD_ACK:
      v[0] = f->u.hold_ack.config_seq;
      v[1] = f->u.hold_ack.result;
      return 2 + hold_to(&f->u.hold_ack.config, v + 2);
    case BB_PWM:
      v[0] = f->u.pwm.left;
      v[1] = f->u.pwm.right;
      v[2] = f->u.pwm.sensor_seq;
      return 3;
    case BB_HEARTBEAT:
      v[0] = f->u.heartbeat.token;
      return 1;
    case BB_HEARTBEAT_ECHO:
      v[0] = f->u.heartbeat_echo.token;
      v[1] = f->u.heartbeat_echo.t_us;
      return 2;
    case BB_CONFIG:
      return config_to(&f->u.config, v);
    case BB_CONFIG_ACK:
      v[0] = f->u.config_ack.config_seq;
      v[1] = f->u.config_ack.result;
      return 2 + config_to(&f->u.config_ack.config, v + 2);
    case BB_FAULT:
      v[0] = f->u.fault.faults;
      v[1] = f->u.fault.raised;
      v[2] = f->u.fault.t_us;
      return 3;
    case BB_HELLO:
      v[0] = f->u.hello.reset_cause;
      v[1] = f->u.hello.firmware_version;
      return 2;
    default:
      return 0;
  }
}

static void unflatten(int type, const long long *v, bb_frame_t *f) {
  int i;
  f->type = (uint8_t)type;
  switch (type) {
    case BB_SENSOR:
      f->u.sensor.t_us = (uint32_t)v[0];
      for (i = 0; i < 3; ++i) {
        f->u.sensor.accel[i] = (int16_t)v[1 + i];
        f->u.sensor.gyro[i] = (int16_t)v[4 + i];
      }
      f->u.sensor.enc[0] = (int32_t)v[7];
      f->u.sensor.enc[1] = (int32_t)v[8];
      f->u.sensor.status = (uint8_t)v[9];
      f->u.sensor.faults = (uint8_t)v[10];
      f->u.sensor.last_cmd_seq = (uint16_t)v[11];
      f->u.sensor.rx_errors = (uint16_t)v[12];
      f->u.sensor.mode = (uint8_t)v[13];
      f->u.sensor.hold_entries = (uint16_t)v[14];
      f->u.sensor.hold_handbacks = (uint16_t)v[15];
      break;
    case BB_ARM: f->u.arm.arm = (uint8_t)v[0]; break;
    case BB_HOLD_CONFIG: hold_from(v, &f->u.hold_config); break;
    case BB_HOLD_ACK:
      f->u.hold_ack.config_seq = (uint16_t)v[0];
      f->u.hold_ack.result = (uint8_t)v[1];
      hold_from(v + 2, &f->u.hold_ack.config);
      break;
    case BB_PWM:
      f->u.pwm.left = (int16_t)v[0];
      f->u.pwm.right = (int16_t)v[1];
      f->u.pwm.sensor_seq = (uint16_t)v[2];
      break;
    case BB_HEARTBEAT: f->u.heartbeat.token = (uint32_t)v[0]; break;
    case BB_HEARTBEAT_ECHO:
      f->u.heartbeat_echo.token = (uint32_t)v[0];
      f->u.heartbeat_echo.t_us = (uint32_t)v[1];
      break;
    case BB_CONFIG: config_from(v, &f->u.config); break;
    case BB_CONFIG_ACK:
      f->u.config_ack.config_seq = (uint16_t)v[0];
      f->u.config_ack.result = (uint8_t)v[1];
      config_from(v + 2, &f->u.config_ack.config);
      break;
    case BB_FAULT:
      f->u.fault.faults = (uint8_t)v[0];
      f->u.fault.raised = (uint8_t)v[1];
      f->u.fault.t_us = (uint32_t)v[2];
      break;
    case BB_HELLO:
      f->u.hello.reset_cause = (uint8_t)v[0];
      f->u.hello.firmware_version = (uint16_t)v[1];
      break;
    default: break;
  }
}

static void check(int ok, int lineno, const char *what) {
  ++checks;
  if (!ok) fail(lineno, what);
}

static uint8_t stream[8192];
static bb_hold_config_t hold_cfg;
static bb_hold_state_t hold_st;
static int hold_steps = 0;
static size_t stream_len = 0;
static int stream_frames = 0;

static void run_line(char *line, int lineno) {
  uint8_t a[600], b[600], out[600];
  char *kind = strtok(line, " \n");
  if (!kind || kind[0] == '#') return;
  if (strcmp(kind, "crc") == 0) {
    int n = parse_hex(strtok(NULL, " \n"), a, sizeof a);
    unsigned long want = strtoul(strtok(NULL, " \n"), NULL, 16);
    check(n >= 0 && bb_crc16(a, (size_t)n) == want, lineno, "crc");
  } else if (strcmp(kind, "cobs") == 0) {
    int n = parse_hex(strtok(NULL, " \n"), a, sizeof a);
    int m = parse_hex(strtok(NULL, " \n"), b, sizeof b);
    size_t w = bb_cobs_encode(a, (size_t)n, out);
    int d;
    check(n >= 0 && m >= 0 && w == (size_t)m && memcmp(out, b, w) == 0, lineno, "cobs encode");
    d = bb_cobs_decode(b, (size_t)m, out, sizeof out);
    check(d == n && memcmp(out, a, (size_t)n) == 0, lineno, "cobs decode");
  } else if (strcmp(kind, "frame") == 0) {
    long long v[MAX_FIELDS], got[MAX_FIELDS];
    bb_frame_t f, g;
    int type = type_from_name(strtok(NULL, " \n"));
    long seq = strtol(strtok(NULL, " \n"), NULL, 10);
    char *fields = strtok(NULL, " \n");
    char *raw_hex = strtok(NULL, " \n");
    char *wire_hex = strtok(NULL, " \n");
    int nraw = parse_hex(raw_hex, a, sizeof a);
    int nwire = parse_hex(wire_hex, b, sizeof b);
    int nf = parse_fields(fields, v);
    int i, same;
    size_t n;
    memset(&f, 0, sizeof f);
    check(type > 0 && nraw > 0 && nwire > 0, lineno, "frame line parse");
    unflatten(type, v, &f);
    f.seq = (uint16_t)seq;
    n = bb_pack_raw(&f, out);
    check(n == (size_t)nraw && memcmp(out, a, n) == 0, lineno, "frame pack_raw");
    n = bb_encode(&f, out);
    check(n == (size_t)nwire && memcmp(out, b, n) == 0, lineno, "frame encode");
    memset(&g, 0, sizeof g);
    check(bb_decode(b, (size_t)nwire - 1, &g) == BB_OK, lineno, "frame decode result");
    check(g.type == type && g.seq == seq, lineno, "frame decode header");
    same = flatten(&g, got) == nf;
    for (i = 0; same && i < nf; ++i) same = got[i] == v[i];
    check(same, lineno, "frame decode fields");
    if (stream_len + (size_t)nwire < sizeof stream) {
      memcpy(stream + stream_len, b, (size_t)nwire);
      stream_len += (size_t)nwire;
      ++stream_frames;
    }
  } else if (strcmp(kind, "bad") == 0) {
    bb_frame_t f;
    int want = result_from_name(strtok(NULL, " \n"));
    int n = parse_hex(strtok(NULL, " \n"), a, sizeof a);
    check(n >= 0 && bb_decode(a, (size_t)n, &f) == want, lineno, "bad frame result");
    if (stream_len + (size_t)n + 1 < sizeof stream) {
      memcpy(stream + stream_len, a, (size_t)n);
      stream_len += (size_t)n;
      stream[stream_len++] = 0;
    }
  } else if (strcmp(kind, "config") == 0) {
    long long v[MAX_FIELDS];
    bb_config_t c;
    char *fields = strtok(NULL, " \n");
    long want = strtol(strtok(NULL, " \n"), NULL, 10);
    parse_fields(fields, v);
    config_from(v, &c);
    check(bb_config_check(&c) == want, lineno, "config check");
  } else if (strcmp(kind, "holdcfg") == 0) {
    long long v[MAX_FIELDS];
    bb_hold_config_t c;
    char *fields = strtok(NULL, " \n");
    long want = strtol(strtok(NULL, " \n"), NULL, 10);
    parse_fields(fields, v);
    hold_from(v, &c);
    check(bb_hold_check(&c) == want, lineno, "hold config check");
  } else if (strcmp(kind, "holdseq") == 0) {
    long long v[MAX_FIELDS];
    strtok(NULL, " \n"); /* name */
    parse_fields(strtok(NULL, " \n"), v);
    hold_from(v, &hold_cfg);
    bb_hold_init(&hold_st);
  } else if (strcmp(kind, "hold") == 0) {
    /* in: armed,tilt_fault,have_cmd,age_ms,cmd_l,cmd_r,tilt_urad,rate_urad_s,wheel_mcps,wd_ms
     * out: pwm_l,pwm_r,mode,entries,handbacks,timeouts (PWM within 1 count: float32 duty) */
    long long v[MAX_FIELDS], w[MAX_FIELDS];
    bb_hold_in_t in;
    int16_t out2[2];
    char *ins = strtok(NULL, " \n");
    char *outs = strtok(NULL, " \n");
    parse_fields(ins, v); /* parse_fields uses strtok: take both tokens first */
    parse_fields(outs, w);
    in.armed = (uint8_t)v[0];
    in.tilt_fault = (uint8_t)v[1];
    in.have_cmd = (uint8_t)v[2];
    in.cmd_age_ms = (uint32_t)v[3];
    in.cmd_pwm[0] = (int16_t)v[4];
    in.cmd_pwm[1] = (int16_t)v[5];
    in.tilt_rad = 1e-6f * (float)v[6];
    in.rate_radps = 1e-6f * (float)v[7];
    in.wheel_cps = 1e-3f * (float)v[8];
    in.watchdog_ms = (uint16_t)v[9];
    bb_hold_step(&hold_cfg, &hold_st, &in, out2);
    ++hold_steps;
    check(llabs(out2[0] - w[0]) <= 1 && llabs(out2[1] - w[1]) <= 1, lineno, "hold pwm");
    check(hold_st.mode == w[2] && hold_st.entries == w[3] && hold_st.handbacks == w[4] &&
          hold_st.timeouts == w[5], lineno, "hold mode/counters");
  } else {
    fail(lineno, "unknown line kind");
  }
}

static int run_vectors(const char *path) {
  char line[LINE_MAX_CHARS];
  int lineno = 0;
  bb_decoder_t d;
  bb_frame_t f;
  int frames = 0;
  size_t i;
  FILE *fp = fopen(path, "r");
  if (!fp) {
    perror(path);
    return 2;
  }
  while (fgets(line, sizeof line, fp)) {
    run_line(line, ++lineno);
  }
  fclose(fp);
  /* The concatenation of all good and bad frames through the byte-wise stream decoder. */
  bb_decoder_init(&d);
  for (i = 0; i < stream_len; ++i) frames += bb_decoder_feed(&d, stream[i], &f);
  check(frames == stream_frames && (int)d.stats.frames == stream_frames, lineno, "stream frames");
  check(d.stats.crc_errors == 2 && d.stats.cobs_errors == 1 && d.stats.length_errors == 4 &&
        d.stats.version_errors == 1 && d.stats.type_errors == 1, lineno, "stream counters");
  /* An over-long run without delimiter is one overflow, and the decoder recovers after it. */
  for (i = 0; i < 3 * BB_MAX_WIRE; ++i) bb_decoder_feed(&d, 0x55, &f);
  check(d.stats.overflows == 1, lineno, "overflow counted once");
  bb_decoder_feed(&d, 0, &f);
  frames = 0;
  for (i = 0; i < stream_len; ++i) frames += bb_decoder_feed(&d, stream[i], &f);
  check(frames == stream_frames, lineno, "recovers after overflow");
  printf("bbproto host test: %d checks, %d failures (%d frames, %lu stream bytes, %d hold "
         "steps)\n", checks, failures, stream_frames, (unsigned long)stream_len, hold_steps);
  return failures ? 1 : 0;
}

static int run_stdin(void) {
  char line[LINE_MAX_CHARS];
  uint8_t a[LINE_MAX_CHARS / 2];
  long long v[MAX_FIELDS];
  bb_frame_t f;
  while (fgets(line, sizeof line, stdin)) {
    int n, r, k, i;
    line[strcspn(line, "\r\n")] = 0;
    n = parse_hex(line, a, sizeof a);
    if (n < 0) {
      printf("BADHEX\n");
      continue;
    }
    memset(&f, 0, sizeof f);
    r = bb_decode(a, (size_t)n, &f);
    if (r != BB_OK) {
      printf("%d\n", r);
      continue;
    }
    printf("0 %d %d", f.type, f.seq);
    k = flatten(&f, v);
    for (i = 0; i < k; ++i) printf(" %lld", v[i]);
    printf("\n");
  }
  fflush(stdout);
  return 0;
}

int main(int argc, char **argv) {
  if (argc == 2 && strcmp(argv[1], "--stdin") == 0) return run_stdin();
  if (argc == 2) return run_vectors(argv[1]);
  fprintf(stderr, "usage: %s VECTORS | --stdin\n", argv[0]);
  return 2;
}
