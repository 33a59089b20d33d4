// Declarations-only stand-in for the Arduino SAM core, so that `make sketch-check` can
// type-check robogami_due.ino with g++ on the PC (-fsyntax-only; nothing is linked or run).
// Only what the sketch uses, with the core's signatures.
#ifndef ARDUINO_STUB_H
#define ARDUINO_STUB_H
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#define PI 3.1415926535897932384626433832795
#define DEG_TO_RAD 0.017453292519943295769236907684886

unsigned long micros(void);
void delay(unsigned long ms);

class Stream {
 public:
  virtual ~Stream() {}
  virtual int available() = 0;
  virtual int read() = 0;
  virtual int availableForWrite() = 0;
  size_t readBytes(uint8_t* buffer, size_t length);
  size_t write(const uint8_t* buffer, size_t size);
};

class HardwareSerial : public Stream {
 public:
  void begin(unsigned long baud);
  int available() override;
  int read() override;
  int availableForWrite() override;
};

class Serial_ : public Stream {  // the Due's native USB CDC port
 public:
  void begin(uint32_t baud);
  int available() override;
  int read() override;
  int availableForWrite() override;
};

extern HardwareSerial Serial;
extern HardwareSerial Serial2;
extern Serial_ SerialUSB;

#endif
