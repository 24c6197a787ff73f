/*
 * Run the compiled balancebot firmware (ELF) in simavr (ATmega2560 at 16 MHz) with UART0 on a
 * pseudo-terminal, paced to real time, for a given number of simulated seconds.
 *   bb_simavr FIRMWARE.elf SECONDS
 * Prints "PTY <slave path>" once the UART is connected, then "DONE <simulated s> <wall s>".
 * Build: gcc -O2 -Wall -Wextra -I/usr/include/simavr bb_simavr.c -lsimavr -lsimavrparts -lelf
 *        -lpthread -lutil -lm
 * A minimal MPU6050 register model answers on I2C address 0x68 (register pointer + auto-increment,
 * WHO_AM_I 0x68): the robot stands upright (accel z = +8192 counts, 1 g at +-4 g) until the
 * simulated time BB_SIMAVR_TILT_AT (env, s), then reads BB_SIMAVR_TILT_DEG (env, default 60) deg
 * forward tilt. Every change of the
 * L298N direction pins IN1..IN4 (D22..D25 = PA0..PA3) is printed as "PIN <n> <level> <t_us>".
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_twi.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"
#include "parts/uart_pty.h"

#define MPU_ADDR7 0x68

typedef struct {
  avr_irq_t *irq;
  avr_t *avr;
  uint8_t reg[128];
  uint8_t ptr;
  uint8_t ptr_set;
  uint8_t selected;
  double tilt_at_s;
  double tilt_deg;
  uint8_t tilted;
} mpu_t;

static void mpu_set_accel(mpu_t *m, int16_t ax, int16_t az) {
  m->reg[0x3B] = (uint8_t)((uint16_t)ax >> 8);
  m->reg[0x3C] = (uint8_t)(ax & 0xFF);
  m->reg[0x3F] = (uint8_t)((uint16_t)az >> 8);
  m->reg[0x40] = (uint8_t)(az & 0xFF);
}

static void mpu_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
  mpu_t *m = (mpu_t *)param;
  avr_twi_msg_irq_t v;
  (void)irq;
  v.u.v = value;
  if (!m->tilted && m->tilt_at_s >= 0 &&
      (double)m->avr->cycle / (double)m->avr->frequency >= m->tilt_at_s) {
    double rad = m->tilt_deg * 3.14159265358979 / 180.0; /* forward: -sin, cos at 8192 LSB/g */
    mpu_set_accel(m, (int16_t)(-8192.0 * sin(rad)), (int16_t)(8192.0 * cos(rad)));
    m->tilted = 1;
  }
  if (v.u.twi.msg & TWI_COND_STOP) {
    m->selected = 0;
  }
  if (v.u.twi.msg & TWI_COND_START) {
    m->selected = 0;
    if ((v.u.twi.addr >> 1) == MPU_ADDR7) {
      m->selected = v.u.twi.addr;
      m->ptr_set = (v.u.twi.addr & 1) ? 1 : 0; /* a read continues at the pointer */
      avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, m->selected, 1));
    }
  }
  if (!m->selected) {
    return;
  }
  if (v.u.twi.msg & TWI_COND_WRITE) {
    avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, m->selected, 1));
    if (!m->ptr_set) {
      m->ptr = v.u.twi.data & 0x7F;
      m->ptr_set = 1;
    } else {
      if (m->ptr < 0x3B || m->ptr > 0x48) m->reg[m->ptr] = v.u.twi.data; /* config registers */
      m->ptr = (uint8_t)((m->ptr + 1) & 0x7F);
    }
  }
  if (v.u.twi.msg & TWI_COND_READ) {
    uint8_t data = m->reg[m->ptr];
    m->ptr = (uint8_t)((m->ptr + 1) & 0x7F);
    avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_READ, m->selected, data));
  }
}

static const char *mpu_irq_names[2] = {"8>mpu.in", "32<mpu.out"};

static void mpu_attach(avr_t *avr, mpu_t *m, double tilt_at_s, double tilt_deg) {
  memset(m, 0, sizeof *m);
  m->avr = avr;
  m->tilt_at_s = tilt_at_s;
  m->tilt_deg = tilt_deg;
  m->reg[0x75] = MPU_ADDR7;
  mpu_set_accel(m, 0, 8192);
  m->irq = avr_alloc_irq(&avr->irq_pool, 0, 2, mpu_irq_names);
  avr_irq_register_notify(m->irq + TWI_IRQ_OUTPUT, mpu_hook, m);
  avr_connect_irq(m->irq + TWI_IRQ_INPUT, avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT));
  avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), m->irq + TWI_IRQ_OUTPUT);
}

static void pin_hook(struct avr_irq_t *irq, uint32_t value, void *param) {
  avr_t *avr = (avr_t *)param;
  printf("PIN %u %u %.0f\n", (unsigned)(22 + irq->irq), (unsigned)value,
         1e6 * (double)avr->cycle / (double)avr->frequency);
  fflush(stdout);
}

static double now_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int main(int argc, char **argv) {
  elf_firmware_t fw;
  avr_t *avr;
  uart_pty_t pty;
  mpu_t mpu;
  int pin;
  const char *tilt_env = getenv("BB_SIMAVR_TILT_AT");
  double seconds, t0, sim_s = 0.0;
  int state = cpu_Running;
  if (argc != 3) {
    fprintf(stderr, "usage: %s FIRMWARE.elf SECONDS\n", argv[0]);
    return 2;
  }
  seconds = atof(argv[2]);
  if (elf_read_firmware(argv[1], &fw) != 0) {
    fprintf(stderr, "cannot read %s\n", argv[1]);
    return 2;
  }
  avr = avr_make_mcu_by_name("atmega2560");
  if (!avr) {
    fprintf(stderr, "simavr has no atmega2560\n");
    return 2;
  }
  avr_init(avr);
  avr->frequency = 16000000;
  avr->log = 0;
  avr_load_firmware(avr, &fw);
  mpu_attach(avr, &mpu, tilt_env ? atof(tilt_env) : -1.0,
             getenv("BB_SIMAVR_TILT_DEG") ? atof(getenv("BB_SIMAVR_TILT_DEG")) : 60.0);
  for (pin = 0; pin < 4; ++pin) {
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('A'), pin), pin_hook, avr);
  }
  uart_pty_init(avr, &pty);
  uart_pty_connect(&pty, '0');
  printf("PTY %s\n", pty.port[0].slavename);
  fflush(stdout);
  t0 = now_s();
  while (state != cpu_Done && state != cpu_Crashed) {
    int i;
    for (i = 0; i < 2000 && state != cpu_Done && state != cpu_Crashed; ++i) {
      state = avr_run(avr);
    }
    sim_s = (double)avr->cycle / (double)avr->frequency;
    if (sim_s >= seconds) break;
    {
      double ahead = sim_s - (now_s() - t0);
      if (ahead > 0.001) {
        struct timespec ts = {0, (long)(ahead * 1e9)};
        nanosleep(&ts, NULL);
      }
    }
  }
  printf("DONE %.3f %.3f state %d\n", sim_s, now_s() - t0, state);
  fflush(stdout);
  /* No uart_pty_stop(): it signals its thread with SIGINT, which ends the whole process. And
   * no return/exit(): the exit handlers tear simavr down while the uart_pty thread may still
   * be in select() on a closed fd, which glibc aborts on ("bit out of range 0 - FD_SETSIZE on
   * fd_set", seen under load). _exit() ends every thread at once. */
  fflush(NULL);
  _exit(state == cpu_Crashed ? 1 : 0);
}
