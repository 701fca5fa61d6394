// coil_watchdog: a reference amplifier-side watchdog for microdubins_ros's field_driver.
//
// The driver writes one line per field command, by default "BZ {bz:.6e}\n" (tesla, e.g.
// "BZ 1.000000e-02"), and while active re-sends the held field at keepalive_rate (default
// 10 Hz).  This sketch drives the coil from those lines and switches it off by itself when no
// valid line came for TIMEOUT_MS = 2 / keepalive_rate: a driver that died, froze, or lost its
// cable can no longer leave the coil on.  See docs/rig.md ("When the driver dies").
//
// Output (an EXAMPLE: adapt it to your amplifier): a DIR/PWM H-bridge or a current amplifier
// with an enable input.  PWM_PIN carries |Bz| / FULL_SCALE_T as the PWM duty (0-255), DIR_PIN
// the sign (LOW: Bz >= 0, HIGH: Bz < 0), LED_BUILTIN is lit while the output is off because of
// a timeout or a bad line.  The output is 0 at power-up and reset (opening the port resets most
// Arduinos), before the first valid line.
//
// A line is valid if it is PREFIX, one number (strtod: "1.000000e-02", "-5e-3", "0"), optional
// spaces, optional "\r", then "\n", and |Bz| <= FULL_SCALE_T.  Anything else (garbage, a line
// too long, a field above full scale, a different line_format) switches the output off at once
// and does not count as a keep-alive.
//
// Acknowledgement: the driver's default (ack_pattern "") expects none, so SEND_ACK is 0.  With
// SEND_ACK 1 the sketch answers "OK\r\n" to every valid line; then set the driver's
// ack_pattern to "^OK$" (it waits ack_timeout for it, keep-alives included; a missing one is
// a serial fault).  Keep SEND_ACK 0 when the driver expects none: nobody would read the
// answers.
//
// Not compiled in this project's CI (no Arduino toolchain there); test/test_coil_watchdog.py
// checks the constants against the driver's defaults and runs this file's logic on the host
// (g++, with small stand-ins for the Arduino functions).

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define BAUD 115200                        // the driver's `baud` default (config/rig.yaml too)
#define KEEPALIVE_RATE_HZ 10.0             // the driver's `keepalive_rate` default [Hz]
#define TIMEOUT_MS 200UL                   // 2 / KEEPALIVE_RATE_HZ [ms]: no valid line this long -> off
#define FULL_SCALE_T 0.02                  // |Bz| [T] at 100 % duty: the rig's max_field (config/rig.yaml)
#ifndef SEND_ACK
#define SEND_ACK 0                         // 1: answer "OK\r\n" per valid line (driver: ack_pattern "^OK$")
#endif

const char PREFIX[] = "BZ ";              // the driver's default line_format: "BZ {bz:.6e}\n"
const char TERMINATOR = '\n';
const unsigned char PWM_PIN = 9;           // PWM output (Uno: pins 3, 5, 6, 9, 10, 11)
const unsigned char DIR_PIN = 8;           // direction output
const unsigned char FAULT_LED = LED_BUILTIN;

char line[40];                             // one line being received ("BZ -1.000000e-02\r" is 17)
unsigned char length = 0;
bool overflow = false;                     // the line being received is too long: refused at its end
unsigned long last_valid = 0;              // millis() of the last valid line
bool on = false;                           // the output is driven (not forced off)

// Switch the output off (duty 0 first, then the direction) and light the LED.
void output_off() {
  analogWrite(PWM_PIN, 0);
  digitalWrite(DIR_PIN, LOW);
  digitalWrite(FAULT_LED, HIGH);
  on = false;
}

// Drive the output for field bz [T] (|bz| <= FULL_SCALE_T); the duty goes to 0 before the
// direction changes (no reversal at full current on an H-bridge).
void output_field(double bz) {
  int duty = (int)(fabs(bz) / FULL_SCALE_T * 255.0 + 0.5);
  if (duty > 255) duty = 255;
  unsigned char dir = bz < 0.0 ? HIGH : LOW;
  analogWrite(PWM_PIN, 0);
  digitalWrite(DIR_PIN, dir);
  analogWrite(PWM_PIN, duty);
  digitalWrite(FAULT_LED, LOW);
  on = true;
}

// Parse one line (without its "\n"): true and the field in *bz if it is valid.
bool parse_line(char *text, double *bz) {
  size_t n = strlen(text);
  if (n > 0 && text[n - 1] == '\r') text[--n] = '\0';
  size_t p = strlen(PREFIX);
  if (n <= p || strncmp(text, PREFIX, p) != 0) return false;
  char *end = 0;
  double value = strtod(text + p, &end);
  if (end == text + p) return false;       // no number
  while (*end == ' ') end++;
  if (*end != '\0') return false;          // trailing text
  if (isnan(value) || isinf(value) || fabs(value) > FULL_SCALE_T) return false;
  *bz = value;
  return true;
}

// A complete line arrived: apply it (and acknowledge it), or switch off.
void handle_line() {
  line[length] = '\0';
  double bz = 0.0;
  if (!overflow && parse_line(line, &bz)) {
    output_field(bz);
    last_valid = millis();
#if SEND_ACK
    Serial.print("OK\r\n");
#endif
  } else {
    output_off();
  }
  length = 0;
  overflow = false;
}

void setup() {
  pinMode(PWM_PIN, OUTPUT);
  pinMode(DIR_PIN, OUTPUT);
  pinMode(FAULT_LED, OUTPUT);
  output_off();
  Serial.begin(BAUD);
}

void loop() {
  while (Serial.available() > 0) {
    int c = Serial.read();
    if (c < 0) break;
    if (c == TERMINATOR) {
      handle_line();
    } else if (length < sizeof(line) - 1) {
      line[length++] = (char)c;
    } else {
      overflow = true;
    }
  }
  if (on && millis() - last_valid > TIMEOUT_MS) {   // unsigned: right across the millis() wrap
    output_off();
  }
}
