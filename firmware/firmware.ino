// sphbench counter firmware for the Arduino Uno (ATmega328P, 16 MHz).
//
// Timer1 counts the DS3231's 32768 Hz output on T1 (D5). The encoder's reference pulse on
// ICP1 (D8) latches TCNT1 in hardware, so the passage time has no interrupt-latency jitter.
// Overflows extend the 16-bit counter to 32 bits; a capture and an overflow that arrive
// together are told apart by the captured value. Encoder A on D4 (pin change PCINT20) and B
// on INT1 (D3) keep a quadrature position count. A GPS receiver's 1 PPS on INT0 (D2), the
// highest-priority interrupt, latches the same counter at each rising edge ("S" lines): its
// handler reads TCNT1 first, and no handler or critical section of this sketch lasts long
// enough to hold it off by a tick (docs/firmware.md, "Latency"). Every 64 s of counts the loop reads
// the DS3231's temperature over I2C (SDA A4, SCL A5), off the interrupts' path: a slow or
// silent sensor can never delay a latch; AGING reads or writes its aging register.
// Lines follow protocol v3 (docs/protocol.md): "PAYLOAD*CCCC\n" with CCCC the CRC-16/XMODEM
// of PAYLOAD.

#include <Arduino.h>
#include <avr/sleep.h>
#include <util/crc16.h>

#define PROTOCOL_VERSION 3
#define TEXT(x) #x
#define AS_TEXT(x) TEXT(x)
#define FIRMWARE_VERSION "1.2.0"
#define COUNTER_HZ 32768UL
#define BAUD 500000UL
#define COUNTS_PER_TURN 4096L
#define DS3231_ADDRESS 0x68
#define DS3231_TEMPERATURE 0x11  // MSB, then LSB: a 10-bit two's complement, 0.25 C steps
#define DS3231_AGING 0x10        // aging offset, signed: about 0.1 ppm per LSB, + is slower
#define DS3231_CONTROL 0x0E      // control (bit 5 CONV: convert now), then status (bit 2 BSY)
#define ENCODER_A_MASK _BV(4)    // D4 = PD4 = PCINT20 (encoder A); B is PD3 = INT1
#define TEMPERATURE_MASK 0x1FFFFFUL  // a reading at every multiple of 64 * 32768 counts

enum Kind : uint8_t { EV_REF = 'R', EV_HEART = 'H', EV_POS = 'P', EV_PPS = 'S' };

struct Event {
  uint8_t kind;
  uint32_t tick;
  int32_t pos;
};

// Ring of latched events, filled by interrupts, drained by loop().
#define RING 32
static volatile Event ring[RING];
static volatile uint8_t ring_head = 0;
static volatile uint8_t ring_tail = 0;
static volatile uint8_t ring_lost = 0;

static volatile uint16_t overflows = 0;  // high word of the 32-bit counter
static volatile int32_t position = 0;    // quadrature count since reset
static volatile uint8_t ab_state = 0;
static volatile int32_t next_sample = 0;  // next position that latches a sample
static volatile uint16_t sample_phase = 0;  // (turn of next_sample) modulo pos_every
static volatile bool running = true;
static volatile bool temperature_due = false;  // set by the heartbeat, served by loop()
static volatile uint32_t temperature_tick = 0;

static uint16_t seq = 0;
static uint8_t pos_div = 1;      // samples per turn (0 = off)
static uint16_t pos_every = 64;  // one sampled turn in this many
static int32_t sample_step = COUNTS_PER_TURN;

// inlined into each interrupt: a call would make the handler save every call-clobbered
// register, and the handlers' length is what holds the PPS latch off (docs/firmware.md)
static inline __attribute__((always_inline)) void push(uint8_t kind, uint32_t tick, int32_t pos) {
  uint8_t next = (ring_head + 1) % RING;
  if (next == ring_tail) {  // full: loop() skips a sequence number so the host sees a gap
    ring_lost++;
    return;
  }
  ring[ring_head].kind = kind;
  ring[ring_head].tick = tick;
  ring[ring_head].pos = pos;
  ring_head = next;
}

// The 32-bit counter value of a 16-bit capture taken while interrupts were off.
static inline __attribute__((always_inline)) uint32_t extend(uint16_t low) {
  uint16_t high = overflows;
  // An overflow not yet serviced belongs to this value only if the capture came after it,
  // that is if the captured low word is small.
  if ((TIFR1 & _BV(TOV1)) && low < 0x8000) high++;
  return ((uint32_t)high << 16) | low;
}

ISR(TIMER1_CAPT_vect) {
  uint16_t low = ICR1;
  if (running) push(EV_REF, extend(low), position);
}

ISR(TIMER1_OVF_vect) { overflows++; }

// Compare A fires at TCNT1 = 0 and 0x8000: every 32768 counts, about once a second.
ISR(TIMER1_COMPA_vect) {
  uint16_t at = OCR1A;
  OCR1A = at ^ 0x8000;
  if (!running) return;
  uint32_t tick = extend(at);
  push(EV_HEART, tick, position);
  if ((tick & TEMPERATURE_MASK) == 0) {
    temperature_tick = tick;
    temperature_due = true;
  }
}

// Quadrature: 00 -> 10 -> 11 -> 01 is forward.
static const int8_t QUAD[16] = {0, -1, 1, 0, 1, 0, 0, -1, -1, 0, 0, 1, 0, 1, -1, 0};

// A position sample latched by the encoder interrupt, handed to loop() (which queues it):
// the ring's bookkeeping stays out of the handler that runs 17,600 times a second
static volatile uint32_t sample_tick;
static volatile int32_t sample_pos;
static volatile bool sample_full = false;

// Every volatile is read once into a local and written once: the handler's length is what
// holds a PPS latch off (docs/firmware.md, "Latency").
static inline __attribute__((always_inline)) void encoder_edge() {
  uint8_t pins = PIND;  // A on PD4, B on PD3, read together
  // tests, not shifts: -Os makes a shift by 3 a loop (firmware/latency.py bounds no loops)
  uint8_t s = ((pins & _BV(4)) ? 2 : 0) | ((pins & _BV(3)) ? 1 : 0);
  int32_t pos = position + QUAD[(ab_state << 2) | s];
  position = pos;
  ab_state = s;
  int32_t next = next_sample;
  if (pos_div && pos >= next) {
    uint16_t phase = sample_phase;
    // the turn's place in the cycle of pos_every is counted, never divided for: a 32-bit
    // modulo here would hold the PPS interrupt off for 40 us, more than a tick
    if (running && phase == 0) {
      uint16_t low = TCNT1;
      if (sample_full) {
        ring_lost++;  // loop() has not taken the last one: the host sees a gap
      } else {
        sample_tick = extend(low);
        sample_pos = pos;
        sample_full = true;
      }
    }
    next += sample_step;
    next_sample = next;
    if ((next & (COUNTS_PER_TURN - 1)) == 0 && ++phase == pos_every) phase = 0;
    sample_phase = phase;
  }
}

ISR(INT1_vect) { encoder_edge(); }
// D4 is the only enabled pin of its group: any change of the group is a change of A
ISR(PCINT2_vect, ISR_ALIASOF(INT1_vect));  // one handler for both channels, no call between

// The 1 PPS on INT0 (rising edges only): TCNT1 is read first, before anything else.
ISR(INT0_vect) {
  uint16_t low = TCNT1;
  if (running) push(EV_PPS, extend(low), 0);
}

// Output -------------------------------------------------------------------------------
static char line[64];

static void send_line(uint8_t n) {
  uint16_t crc = 0;
  for (uint8_t i = 0; i < n; i++) crc = _crc_xmodem_update(crc, line[i]);
  static const char hex[] = "0123456789ABCDEF";
  line[n++] = '*';
  line[n++] = hex[(crc >> 12) & 15];
  line[n++] = hex[(crc >> 8) & 15];
  line[n++] = hex[(crc >> 4) & 15];
  line[n++] = hex[crc & 15];
  line[n++] = '\n';
  Serial.write((const uint8_t *)line, n);
}

static uint8_t put_u32(uint8_t n, uint32_t v) {
  char tmp[11];
  uint8_t k = 0;
  do {
    tmp[k++] = '0' + (v % 10);
    v /= 10;
  } while (v);
  while (k) line[n++] = tmp[--k];
  return n;
}

// "<kind> 1 <firmware> 32768 <div> <every>": the banner, and the start of a version reply
static uint8_t identity(char kind) {
  uint8_t n = 0;
  line[n++] = kind;
  const char *head = " " AS_TEXT(PROTOCOL_VERSION) " " FIRMWARE_VERSION " ";
  while (*head) line[n++] = *head++;
  n = put_u32(n, COUNTER_HZ);
  line[n++] = ' ';
  n = put_u32(n, pos_div);
  line[n++] = ' ';
  return put_u32(n, pos_every);
}

// The banner starts on a fresh line: whatever half line the host still holds from before
// the reset becomes one corrupt line instead of swallowing the banner.
static void banner() {
  Serial.write('\n');
  send_line(identity('B'));
}

static void reply(const char *text) {
  uint8_t n = 0;
  while (*text && n < 40) line[n++] = *text++;
  send_line(n);
}

// DS3231 temperature over I2C ------------------------------------------------------------
// A TWI master at 100 kHz. Each step's completion is signalled by the TWI interrupt, whose
// handler only notes it (the bus stays held until the loop goes on), and every wait has a
// bound: an absent sensor or a stuck bus costs a few milliseconds of the loop and gives
// "ERR", never a hang. Nothing here runs in an interrupt that latches a passage.
static volatile bool twi_done = false;

ISR(TWI_vect) {
  TWCR &= ~(_BV(TWIE) | _BV(TWINT));  // writing TWINT as 0 leaves the bus as it is
  twi_done = true;
}

// Start a step (TWCR bits besides TWINT, TWEN and TWIE) and wait for the status it ends in.
static bool twi_step(uint8_t bits, uint8_t status, uint8_t also = 0xFF) {
  twi_done = false;
  TWCR = _BV(TWINT) | _BV(TWEN) | _BV(TWIE) | bits;
  for (uint16_t n = 0; !twi_done; n++)
    if (n == 30000) return false;
  uint8_t got = TWSR & 0xF8;
  return got == status || got == also;
}

static void twi_stop() {
  TWCR = _BV(TWINT) | _BV(TWEN) | _BV(TWSTO);
  for (uint16_t n = 0; (TWCR & _BV(TWSTO)) && n < 30000; n++) {
  }
}

// START and the register pointer: the first half of every transfer
static bool twi_address(uint8_t reg) {
  if (!twi_step(_BV(TWSTA), 0x08)) return false;  // START
  TWDR = DS3231_ADDRESS << 1;
  // SLA+W acknowledged: 0x18 on the chip; simavr 1.6 reports it as 0x28 (data
  // acknowledged), which on the chip cannot follow an address, so taking it loses nothing
  if (!twi_step(0, 0x18, 0x28)) return false;
  TWDR = reg;
  return twi_step(0, 0x28);  // register address acknowledged
}

// n registers from reg on; false (and the bus released) when the chip did not answer
static bool twi_read(uint8_t reg, uint8_t *out, uint8_t n) {
  if (!twi_address(reg)) goto fail;
  if (!twi_step(_BV(TWSTA), 0x10)) goto fail;  // repeated START
  TWDR = (DS3231_ADDRESS << 1) | 1;
  if (!twi_step(0, 0x40)) goto fail;  // SLA+R acknowledged
  for (uint8_t i = 0; i < n; i++) {
    bool last = i + 1 == n;  // the last byte is answered with NACK
    if (!twi_step(last ? 0 : _BV(TWEA), last ? 0x58 : 0x50)) goto fail;
    out[i] = TWDR;
  }
  twi_stop();
  return true;
fail:
  twi_stop();
  return false;
}

static bool twi_write(uint8_t reg, uint8_t value) {
  bool ok = twi_address(reg);
  if (ok) {
    TWDR = value;
    ok = twi_step(0, 0x28);  // data acknowledged
  }
  twi_stop();
  return ok;
}

// The register pair 0x11-0x12 as quarter degrees C; false when the sensor did not answer.
static bool read_temperature(int16_t *quarters) {
  uint8_t r[2];
  if (!twi_read(DS3231_TEMPERATURE, r, 2)) return false;
  *quarters = (int16_t)(((uint16_t)r[0] << 8) | r[1]) >> 6;
  return true;
}

// Write the aging register, then force a conversion (CONV) so that it takes effect now;
// a conversion already running (BSY) applies it when it ends, so CONV is left alone then.
static bool write_aging(int8_t value) {
  uint8_t ctl[2];
  if (!twi_write(DS3231_AGING, (uint8_t)value)) return false;
  if (!twi_read(DS3231_CONTROL, ctl, 2)) return false;
  if (ctl[1] & _BV(2)) return true;
  return twi_write(DS3231_CONTROL, ctl[0] | _BV(5));
}

static uint8_t put_i32(uint8_t n, int32_t v) {
  if (v < 0) {
    line[n++] = '-';
    return put_u32(n, (uint32_t)(-v));
  }
  return put_u32(n, (uint32_t)v);
}

static void send_temperature(uint32_t tick) {
  int16_t quarters;
  bool ok = read_temperature(&quarters);
  uint8_t n = 0;
  line[n++] = 'T';
  line[n++] = ' ';
  n = put_u32(n, seq++);
  line[n++] = ' ';
  n = put_u32(n, tick);
  line[n++] = ' ';
  if (ok) {
    n = put_i32(n, quarters);
  } else {
    line[n++] = 'E';
    line[n++] = 'R';
    line[n++] = 'R';
  }
  send_line(n);
}

// Host commands ------------------------------------------------------------------------
static char cmd[32];
static uint8_t cmd_len = 0;
static bool cmd_overflow = false;  // the line was longer than cmd holds: refuse it whole

// a decimal number made of digits only (atol would read "abc" as 0)
static bool parse_number(const char *w, long *out) {
  if (!*w) return false;
  long v = 0;
  for (; *w; w++) {
    if (*w < '0' || *w > '9' || v > 100000L) return false;
    v = v * 10 + (*w - '0');
  }
  *out = v;
  return true;
}

// an optional minus sign, then digits
static bool parse_signed(const char *w, long *out) {
  bool minus = *w == '-';
  if (!parse_number(w + minus, out)) return false;
  if (minus) *out = -*out;
  return true;
}

static bool word_is(const char *a, const char *b) {
  while (*a && *b) {
    char x = *a++, y = *b++;
    if (x >= 'a' && x <= 'z') x -= 32;
    if (x != y) return false;
  }
  return *a == *b;
}

static void handle_command() {
  cmd[cmd_len] = 0;
  char *w[4] = {0, 0, 0, 0};
  uint8_t nw = 0;
  for (char *p = cmd; *p && nw < 4;) {
    while (*p == ' ') *p++ = 0;
    if (!*p) break;
    w[nw++] = p;
    while (*p && *p != ' ') p++;
  }
  if (!nw) return;
  if (word_is(w[0], "VERSION")) {
    uint8_t n = identity('V');
    line[n++] = ' ';
    line[n++] = running ? '1' : '0';
    send_line(n);
  } else if (word_is(w[0], "START")) {
    running = true;
    reply("K START");
  } else if (word_is(w[0], "STOP")) {
    running = false;
    reply("K STOP");
  } else if (word_is(w[0], "AGING") && nw <= 2) {
    if (nw == 2) {
      long v;
      if (!parse_signed(w[1], &v) || v < -128 || v > 127) {
        reply("N AGING bad-number");
        return;
      }
      if (!write_aging((int8_t)v)) {
        reply("N AGING i2c-error");
        return;
      }
    }
    uint8_t a;
    if (!twi_read(DS3231_AGING, &a, 1)) {
      reply("N AGING i2c-error");
      return;
    }
    uint8_t n = 0;
    const char *head = "K AGING ";
    while (*head) line[n++] = *head++;
    n = put_i32(n, (int8_t)a);
    send_line(n);
  } else if (word_is(w[0], "CONFIG") && nw == 4 && word_is(w[1], "POS")) {
    long div, every;
    if (!parse_number(w[2], &div) || !parse_number(w[3], &every)) {
      reply("N CONFIG bad-number");
      return;
    }
    if (div > 64 || every < 1 || every > 65535 || (div && COUNTS_PER_TURN % div)) {
      reply("N CONFIG bad-division");
      return;
    }
    // the divisions are done with interrupts on (a 32-bit one takes 40 us, over a tick of
    // the PPS's latency); an encoder edge meanwhile at most delays the first sample a turn
    noInterrupts();
    int32_t now = position;
    interrupts();
    int32_t step = div ? COUNTS_PER_TURN / div : COUNTS_PER_TURN;
    int32_t ns = (now / step + 1) * step;
    uint16_t phase = (uint16_t)((ns / COUNTS_PER_TURN) % every);
    noInterrupts();
    pos_div = div;
    pos_every = every;
    sample_step = step;
    next_sample = ns;
    sample_phase = phase;
    interrupts();
    uint8_t n = 0;
    const char *head = "K CONFIG POS ";
    while (*head) line[n++] = *head++;
    n = put_u32(n, div);
    line[n++] = ' ';
    n = put_u32(n, every);
    send_line(n);
  } else {
    reply("N unknown-command");
  }
}

void setup() {
  Serial.begin(BAUD);
  pinMode(2, INPUT);  // the PPS: a push-pull output of the receiver (or its 5 V buffer)
  pinMode(3, INPUT_PULLUP);
  pinMode(4, INPUT_PULLUP);
  pinMode(5, INPUT);
  pinMode(8, INPUT);
  // I2C to the DS3231: the internal pull-ups beside the ChronoDot's own, 100 kHz
  PORTC |= _BV(4) | _BV(5);
  TWSR = 0;
  TWBR = ((F_CPU / 100000UL) - 16) / 2;
  TWCR = _BV(TWEN);
  noInterrupts();
  // encoder first, counter last: the position count and the counter start together
  EICRA = _BV(ISC01) | _BV(ISC00) | _BV(ISC10);  // INT0 (PPS) rising, INT1 (B) any change
  EIFR = _BV(INTF0) | _BV(INTF1);
  EIMSK = _BV(INT0) | _BV(INT1);
  PCMSK2 = ENCODER_A_MASK;  // D4 (A) alone in its group
  PCIFR = _BV(PCIF2);
  PCICR = _BV(PCIE2);
  ab_state = (((PIND >> 4) & 1) << 1) | ((PIND >> 3) & 1);
  next_sample = sample_step;
  sample_phase = 1;  // next_sample is the start of turn 1
  TCCR1A = 0;
  TCCR1B = 0;
  TCNT1 = 0;
  OCR1A = 0x8000;
  TIFR1 = 0xFF;
  TIMSK1 = _BV(ICIE1) | _BV(TOIE1) | _BV(OCIE1A);
  // external clock on T1, rising edge; input capture on the rising edge with noise canceller
  TCCR1B = _BV(ICNC1) | _BV(ICES1) | _BV(CS12) | _BV(CS11) | _BV(CS10);
  interrupts();
  banner();
}

// Sleep until the next interrupt when there is nothing to send or read: every event that
// matters (capture, compare, overflow, encoder edge, UART) is an interrupt.
static void idle() {
  set_sleep_mode(SLEEP_MODE_IDLE);
  noInterrupts();
  if (ring_tail == ring_head && !Serial.available() && !temperature_due && !sample_full) {
    sleep_enable();
    interrupts();  // the instruction after SEI runs before any interrupt: no lost wake-up
    sleep_cpu();
    sleep_disable();
  }
  interrupts();
}

void loop() {
  idle();
  if (sample_full) {
    noInterrupts();
    push(EV_POS, sample_tick, sample_pos);
    sample_full = false;
    interrupts();
  }
  while (ring_tail != ring_head) {
    Event e;
    noInterrupts();
    e.kind = ring[ring_tail].kind;
    e.tick = ring[ring_tail].tick;
    e.pos = ring[ring_tail].pos;
    ring_tail = (ring_tail + 1) % RING;
    uint8_t lost = ring_lost;
    ring_lost = 0;
    interrupts();
    seq += lost;
    uint8_t n = 0;
    line[n++] = e.kind;
    line[n++] = ' ';
    n = put_u32(n, seq++);
    line[n++] = ' ';
    n = put_u32(n, e.tick);
    if (e.kind != EV_REF && e.kind != EV_PPS) {
      line[n++] = ' ';
      n = put_u32(n, (uint32_t)e.pos);
    }
    send_line(n);
  }
  if (temperature_due) {
    noInterrupts();
    uint32_t tick = temperature_tick;
    temperature_due = false;
    interrupts();
    send_temperature(tick);
  }
  while (Serial.available()) {
    char c = Serial.read();
    if (c == '\n' || c == '\r') {
      if (cmd_overflow) reply("N line-too-long");
      else if (cmd_len) handle_command();
      cmd_len = 0;
      cmd_overflow = false;
    } else if (cmd_len < sizeof(cmd) - 1) {
      cmd[cmd_len++] = c;
    } else {
      cmd_overflow = true;
    }
  }
}
