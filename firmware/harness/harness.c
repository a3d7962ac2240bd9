/*
 * sphbench-avr: runs the compiled counter firmware in simavr, fed by the simulated bench.
 *
 *   sphbench-avr firmware.elf
 *
 * The firmware's UART is bridged to a pseudo-terminal whose path is printed on stdout
 * ("PTY /dev/pts/N"), so the host driver opens it like a real Uno. When a program first
 * opens the pty the harness prints "OPEN 0" and the AVR starts from reset at cycle 0; every
 * later opening resets the AVR again, as the Uno's DTR line does ("OPEN <cycle>").
 * Cycles on stdin and stdout count from the first opening, across resets.
 *
 * The bench's signals arrive on stdin as 32-byte binary records, in time order (little
 * endian):
 *   double t      time in AVR cycles since the start (fractional)
 *   double x      kind 1: clock half-period in cycles from t on
 *   double y      kind 1: clock phase at t, in half periods (rising edges at even values)
 *   uint8  kind   1 = clock rate, 2 = reference pin level, 3 = encoder A/B state
 *                 (bit 1 = A, bit 0 = B), 4 = horizon (all records up to t were sent),
 *                 5 = a DS3231 temperature conversion: x degrees C (NaN: from t on the
 *                 sensor answers nothing on the bus), 6 = the 1 PPS pin level (D2)
 *   uint8  value  pin level or A/B state
 *   6 bytes pad
 * When the firmware starts Timer1 on the external clock (its write of TCCR1B) the harness
 * prints "COUNTING <cycle>": the counter's zero.
 * The harness never simulates past the last horizon it was given, so AVR time and bench
 * time stay locked. The clock edges themselves are generated here: the rising edge n
 * falls exactly where the counter phase reaches n, so the latched count equals the bench's
 * ground truth.
 *
 * A DS3231 sits on the AVR's TWI bus at address 0x68: a register pointer set by the first
 * byte written, reads that return register after register. Its temperature registers
 * 0x11-0x12 hold the latest conversion as the chip stores it (10-bit two's complement,
 * 0.25 C steps, upper bits of 0x12). A write of the aging register 0x10 is printed as
 * "AGING <value> <cycle>" (value signed) and one that sets CONV (bit 5 of 0x0E) as
 * "CONV <cycle>", for the bench to follow; the conversion ends at once (CONV clears).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <unistd.h>

#include <simavr/avr_ioport.h>
#include <simavr/avr_twi.h>
#include <simavr/avr_uart.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>
#include <simavr/sim_irq.h>
#include <simavr/sim_cycle_timers.h>

#pragma pack(push, 1)
typedef struct {
  double t;
  double x;
  double y;
  uint8_t kind;
  uint8_t value;
  uint8_t pad[6];
} record_t;
#pragma pack(pop)

enum { K_RATE = 1, K_REF = 2, K_ENC = 3, K_HORIZON = 4, K_TEMP = 5, K_PPS = 6 };

static avr_t *avr;
static avr_irq_t *pin_clock, *pin_ref, *pin_a, *pin_b, *pin_pps, *uart_in;
static int pty_master = -1;
static double horizon = 0.0;
static double offset = 0.0;
static int port_open = 0;  /* a program has the pty open (the Uno's port) */  /* absolute cycle = avr->cycle + offset (simavr may zero it) */

/* clock generator: edges at t0 + k * half (k even = rising) */
static double clk_t0 = 0.0, clk_half = 0.0, clk_next = INFINITY;
static long clk_k = 0;
static int clk_level = 0;

/* queue of pending bench records */
#define QMAX 65536
static record_t queue[QMAX];
static int q_head = 0, q_tail = 0;

static uint8_t rx_buf[4096];
static uint8_t enc_state = 0;
static int counting = 0;
static int rx_len = 0, rx_pos = 0, uart_xon = 1;

/* the DS3231 on the TWI bus */
#define DS3231_ADDRESS 0x68
static struct {
  avr_irq_t *irq;   /* [TWI_IRQ_INPUT] to the AVR, [TWI_IRQ_OUTPUT] from it */
  uint8_t reg[0x13];
  uint8_t pointer;
  int selected;     /* addressed since the last START */
  int first_write;  /* the next byte written sets the pointer */
  int present;      /* answers its address (0: a sensor that says nothing) */
} rtc;

static void ds3231_set_temperature(double celsius) {
  if (isnan(celsius)) {
    rtc.present = 0;
    return;
  }
  rtc.present = 1;
  long q = lround(celsius * 4.0);
  if (q < -512) q = -512;
  if (q > 511) q = 511;
  uint16_t v = (uint16_t)((int16_t)q << 6);
  rtc.reg[0x11] = v >> 8;
  rtc.reg[0x12] = v & 0xC0;
}

static void ds3231_hook(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  avr_twi_msg_irq_t v;
  v.u.v = value;
  if (v.u.twi.msg & TWI_COND_STOP) rtc.selected = 0;
  if (v.u.twi.msg & TWI_COND_START) {
    rtc.selected = 0;
    if (rtc.present && (v.u.twi.addr >> 1) == DS3231_ADDRESS) {
      rtc.selected = 1;
      rtc.first_write = 1;
      avr_raise_irq(rtc.irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
    }
  }
  if (!rtc.selected) return;
  if (v.u.twi.msg & TWI_COND_WRITE) {
    avr_raise_irq(rtc.irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
    if (rtc.first_write) {
      rtc.pointer = v.u.twi.data % sizeof rtc.reg;
    } else {
      uint8_t at = rtc.pointer++ % sizeof rtc.reg, data = v.u.twi.data;
      double cycle = (double)avr->cycle + offset;
      if (at == 0x10) {
        printf("AGING %d %.0f\n", (int)(int8_t)data, cycle);
        fflush(stdout);
      }
      if (at == 0x0E && (data & 0x20)) {
        printf("CONV %.0f\n", cycle);
        fflush(stdout);
        data &= ~0x20;  /* the conversion is over before the firmware can look */
      }
      rtc.reg[at] = data;
    }
    rtc.pointer %= sizeof rtc.reg;
    rtc.first_write = 0;
  }
  if (v.u.twi.msg & TWI_COND_READ) {
    uint8_t data = rtc.reg[rtc.pointer];
    rtc.pointer = (rtc.pointer + 1) % sizeof rtc.reg;
    avr_raise_irq(rtc.irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_READ, v.u.twi.addr, data));
  }
}

static void ds3231_attach(void) {
  static const char *names[2] = {"8>ds3231.out", "32<ds3231.in"};
  memset(&rtc, 0, sizeof rtc);
  rtc.present = 1;
  rtc.reg[0x0E] = 0x1C;  /* the control register at power-up: INTCN, RS2, RS1 */
  rtc.reg[0x0F] = 0x08;  /* status: EN32kHz */
  ds3231_set_temperature(25.0);
  rtc.irq = avr_alloc_irq(&avr->irq_pool, 0, 2, names);
  avr_irq_register_notify(rtc.irq + TWI_IRQ_OUTPUT, ds3231_hook, NULL);
  avr_connect_irq(rtc.irq + TWI_IRQ_INPUT, avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT));
  avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), rtc.irq + TWI_IRQ_OUTPUT);
}

static void fatal(const char *what) {
  fprintf(stderr, "sphbench-avr: %s: %s\n", what, strerror(errno));
  exit(1);
}

/* stdin through a buffer of its own: the bench sends thousands of records a second, and a
 * read() per record was most of the harness's time */
static uint8_t in_buf[1 << 16];
static size_t in_len = 0, in_pos = 0;

static int read_full(void *buf, size_t n) {
  uint8_t *p = buf;
  while (n) {
    if (in_pos == in_len) {
      ssize_t k = read(0, in_buf, sizeof in_buf);
      if (k == 0) return 0;
      if (k < 0) {
        if (errno == EINTR) continue;
        fatal("stdin");
      }
      in_len = (size_t)k;
      in_pos = 0;
    }
    size_t take = in_len - in_pos < n ? in_len - in_pos : n;
    memcpy(p, in_buf + in_pos, take);
    in_pos += take;
    p += take;
    n -= take;
  }
  return 1;
}

/* Read records until the queue holds everything up to a new horizon. */
static int refill(void) {
  record_t r;
  while (1) {
    if (!read_full(&r, sizeof r)) return 0;
    if (r.kind == K_HORIZON) {
      horizon = r.t;
      return 1;
    }
    int next = (q_tail + 1) % QMAX;
    if (next == q_head) {
      fprintf(stderr, "sphbench-avr: record queue full\n");
      exit(1);
    }
    queue[q_tail] = r;
    q_tail = next;
  }
}

static void apply(const record_t *r) {
  switch (r->kind) {
    case K_RATE:
      /* edge k (k even: rising) falls at clk_t0 + k * half on this stretch */
      clk_half = r->x;
      clk_t0 = r->t - r->y * r->x;
      clk_k = (long)ceil(r->y);
      clk_next = clk_t0 + (double)clk_k * clk_half;
      if (r->t == 0.0) {
        /* the level the pin already has; no edge is counted before Timer1 is set up */
        clk_level = ((long)floor(r->y) & 1) == 0;
        avr_raise_irq(pin_clock, clk_level);
      }
      break;
    case K_REF:
      avr_raise_irq(pin_ref, r->value ? 1 : 0);
      break;
    case K_ENC:
      enc_state = r->value;
      avr_raise_irq(pin_a, (r->value >> 1) & 1);
      avr_raise_irq(pin_b, r->value & 1);
      break;
    case K_TEMP:
      ds3231_set_temperature(r->x);
      break;
    case K_PPS:
      avr_raise_irq(pin_pps, r->value ? 1 : 0);
      break;
  }
}

/* The one scheduler: at each call, apply every clock edge and record due by now, in exact
 * time order, then come back at the next one (never past the horizon). */
static avr_cycle_count_t tick(avr_t *a, avr_cycle_count_t when, void *param) {
  (void)a;
  (void)param;
  double now = (double)when + offset;
  for (;;) {
    double next_rec = q_head != q_tail ? queue[q_head].t : INFINITY;
    double next = clk_next < next_rec ? clk_next : next_rec;
    if (next > now) break;
    if (clk_next <= next_rec) {
      clk_level = !(clk_k & 1);  /* even k: rising edge */
      avr_raise_irq(pin_clock, clk_level);
      clk_k++;
      clk_next = clk_t0 + (double)clk_k * clk_half;
    } else {
      apply(&queue[q_head]);
      q_head = (q_head + 1) % QMAX;
    }
  }
  double next_rec = q_head != q_tail ? queue[q_head].t : INFINITY;
  double next = clk_next < next_rec ? clk_next : next_rec;
  if (next > horizon) next = horizon;
  double local = ceil(next - offset);
  avr_cycle_count_t c = local > 0 ? (avr_cycle_count_t)local : 0;
  if (c <= when) c = when + 1;
  return c;
}

/* the host closed the port: say so once, with the cycle, so that a client can wait for it */
static void note_closed(void) {
  if (!port_open) return;
  port_open = 0;
  /* what the host left unread dies with the session: a quick reopen must not find it
     before the harness has seen the opening and reset the AVR */
  tcflush(pty_master, TCOFLUSH);
  printf("CLOSED %.0f\n", (double)avr->cycle + offset);
  fflush(stdout);
}

/* UART: bytes from the firmware go to the pty; bytes from the pty go in when it has room */
static void uart_out_hook(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  uint8_t b = value;
  /* a closed USB port keeps nothing: what the firmware sends until the harness has seen the
     next opening (and reset the AVR for it) is dropped, never left for the next session */
  if (!port_open) return;
  /* wait while the host is slow to read; drop the byte when nobody has the port open */
  while (pty_master >= 0 && write(pty_master, &b, 1) < 0 && errno == EAGAIN) {
    struct pollfd p = {pty_master, POLLOUT | POLLHUP, 0};
    poll(&p, 1, 100);
    if (p.revents & POLLHUP) {
      note_closed();
      break;
    }
  }
}

static void xon_hook(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)value; (void)param;
  uart_xon = 1;
}

static void xoff_hook(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)value; (void)param;
  uart_xon = 0;
}

static void feed_uart(void) {
  if (rx_pos >= rx_len) {
    ssize_t k = read(pty_master, rx_buf, sizeof rx_buf);
    if (k <= 0) return;
    rx_len = (int)k;
    rx_pos = 0;
  }
  while (uart_xon && rx_pos < rx_len) avr_raise_irq(uart_in, rx_buf[rx_pos++]);
}

/* TCCR1B written: once it selects the external clock, the counter runs from zero */
static void tccr1b_hook(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  if (!counting && (value & 7) == 7) {
    counting = 1;
    printf("COUNTING %.0f\n", (double)avr->cycle + offset);
    fflush(stdout);
  }
}

/* simavr's default sleep waits in real time; the bench sets the pace, so skip ahead */
static void no_sleep(avr_t *a, avr_cycle_count_t how_long) {
  (void)a;
  (void)how_long;
}

static int slave_open(void) {
  struct pollfd p = {pty_master, POLLHUP | POLLOUT, 0};
  if (poll(&p, 1, 0) < 0) return 0;
  return !(p.revents & POLLHUP);
}

/* The port was opened again: reset the AVR (the Uno's DTR auto-reset), keep bench time. */
static void reset_avr(void) {
  double before = (double)avr->cycle + offset;
  tcflush(pty_master, TCOFLUSH);  /* what the old run left unread goes with the reset */
  avr_reset(avr);
  offset = before - (double)avr->cycle;
  counting = 0;
  /* the pins keep the levels the outside world drives */
  avr_raise_irq(pin_clock, clk_level);
  avr_raise_irq(pin_ref, 0);
  avr_raise_irq(pin_pps, 0);
  avr_raise_irq(pin_a, (enc_state >> 1) & 1);
  avr_raise_irq(pin_b, enc_state & 1);
  avr_cycle_timer_register(avr, 1, tick, NULL);
  printf("OPEN %.0f\n", before);
  fflush(stdout);
}

int main(int argc, char **argv) {
  if (argc != 2) {
    fprintf(stderr, "usage: sphbench-avr firmware.elf\n");
    return 2;
  }
  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(argv[1], &fw)) {
    fprintf(stderr, "sphbench-avr: cannot read %s\n", argv[1]);
    return 1;
  }
  avr = avr_make_mcu_by_name("atmega328p");
  if (!avr) {
    fprintf(stderr, "sphbench-avr: simavr has no atmega328p core\n");
    return 1;
  }
  avr_init(avr);
  avr->frequency = 16000000;
  avr->log = 0;
  avr->sleep = no_sleep;
  avr_load_firmware(avr, &fw);

  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~(AVR_UART_FLAG_POLL_SLEEP | AVR_UART_FLAG_STDIO);
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                          uart_out_hook, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                          xon_hook, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                          xoff_hook, NULL);
  pin_clock = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 5);  /* T1 */
  pin_ref = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 0);    /* ICP1 */
  pin_a = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 4);      /* D4, PCINT20 */
  pin_pps = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 2);    /* D2, INT0 */
  pin_b = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), 3);      /* INT1 */

  avr_irq_register_notify(avr_iomem_getirq(avr, 0x81, NULL, 8), tccr1b_hook, NULL);
  ds3231_attach();

  pty_master = posix_openpt(O_RDWR | O_NOCTTY);
  if (pty_master < 0 || grantpt(pty_master) || unlockpt(pty_master)) fatal("pty");
  /* raw mode on the slave side, as the Uno's USB serial is */
  {
    int s = open(ptsname(pty_master), O_RDWR | O_NOCTTY);
    if (s < 0) fatal("pty slave");
    struct termios tio;
    tcgetattr(s, &tio);
    cfmakeraw(&tio);
    tcsetattr(s, TCSANOW, &tio);
    close(s);
  }
  fcntl(pty_master, F_SETFL, O_NONBLOCK);
  printf("PTY %s\n", ptsname(pty_master));
  fflush(stdout);

  /* the Uno starts when its port is opened (DTR reset) */
  while (!slave_open()) usleep(2000);
  printf("OPEN 0\n");
  fflush(stdout);
  port_open = 1;

  if (!refill()) return 0;
  avr_cycle_timer_register(avr, 1, tick, NULL);
  long long steps = 0;
  for (;;) {
    while ((double)avr->cycle + offset >= horizon) {
      if (!refill()) return 0;
      avr_cycle_timer_cancel(avr, tick, NULL);
      avr_cycle_timer_register(avr, 1, tick, NULL);
    }
    int state = avr_run(avr);
    if (state == cpu_Done || state == cpu_Crashed) {
      fprintf(stderr, "sphbench-avr: the firmware stopped (state %d)\n", state);
      return 1;
    }
    if ((++steps & 0xFFF) == 0) {
      int open_now = slave_open();
      if (open_now && !port_open) reset_avr();
      if (!open_now) note_closed();
      port_open = open_now;
      if (open_now) feed_uart();
    }
  }
}
